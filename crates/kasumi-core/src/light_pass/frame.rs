//! Light-space frames: where a point lands in a light's shadow buffer, and the ray through a
//! texel.
//!
//! A directional light gets one orthographic face perpendicular to its travel direction,
//! covering exactly the light-space footprint of the volumes it sees. A point light gets one
//! perspective face aimed at the scene when every volume lies well in front of it (half-angle
//! ≤ 60° from the axis), else a cube of six 90° faces. Texel `(i, j)` of a face has its centre
//! at `origin + (i + ½, j + ½)·texel` in the face's plane coordinates (world units for
//! orthographic faces, tangents of the angle off the axis for perspective ones).

use glam::{IVec2, Vec2, Vec3};

use super::buffer::floor;

/// Plane coordinates beyond the face edge that a cube face still stores, in texels, so that
/// bilinear reads at the edge of a face have all four taps.
const CUBE_MARGIN_TEXELS: f32 = 2.0;

/// Largest angle off the axis a single perspective face covers before a cube is used.
const MAX_HALF_ANGLE_TAN: f32 = 1.732_050_8; // tan 60°

/// How a face projects.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Projection {
    /// Parallel rays along `w`.
    Orthographic,
    /// Rays from `position` through the plane `w = 1`.
    Perspective {
        /// The light's position.
        position: Vec3,
    },
}

/// One 2D shadow buffer's geometry.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Face {
    pub projection: Projection,
    /// Plane axes and the axis along which light travels (orthonormal).
    pub u: Vec3,
    pub v: Vec3,
    pub w: Vec3,
    /// Plane coordinates of the corner of texel (0, 0).
    pub origin: Vec2,
    /// Texel edge in plane units.
    pub texel: f32,
    /// Texels along u and v.
    pub size: IVec2,
}

impl Face {
    /// Plane coordinates of world point `x`; `None` behind a perspective face.
    #[must_use]
    pub fn plane(&self, x: Vec3) -> Option<Vec2> {
        match self.projection {
            Projection::Orthographic => Some(Vec2::new(x.dot(self.u), x.dot(self.v))),
            Projection::Perspective { position } => {
                let d = x - position;
                let z = d.dot(self.w);
                (z > 1e-6 * d.length()).then(|| Vec2::new(d.dot(self.u), d.dot(self.v)) / z)
            }
        }
    }

    /// Continuous texel coordinates (texel centres at `i + ½`) of plane coordinates `p`.
    #[must_use]
    pub(crate) fn texel_coords(&self, p: Vec2) -> Vec2 {
        (p - self.origin) * (1.0 / self.texel)
    }

    /// The ray through the centre of texel `t` that reaches the point `near`: its origin and
    /// unit direction, and where integration starts (`-∞` for parallel light, the light itself
    /// for a point light).
    #[must_use]
    pub(crate) fn texel_ray(&self, t: IVec2, near: Vec3) -> (Vec3, Vec3, f32) {
        let p = self.origin + (t.as_vec2() + 0.5) * self.texel;
        match self.projection {
            Projection::Orthographic => {
                // The point of the ray at `near`'s depth, so offsets stay small.
                let o = p.x * self.u + p.y * self.v + near.dot(self.w) * self.w;
                (o, self.w, f32::NEG_INFINITY)
            }
            Projection::Perspective { position } => (position, (self.w + p.x * self.u + p.y * self.v).normalize(), 0.0),
        }
    }

    /// Texel rectangle `[x0, x1) × [y0, y1)` (clipped to the face) that the parallelepiped
    /// `centre ± a0 ± a1 ± a2` can touch; `None` when it misses the face.
    #[must_use]
    pub fn footprint(&self, centre: Vec3, axes: [Vec3; 3]) -> Option<[i32; 4]> {
        let (lo, hi) = match self.projection {
            Projection::Orthographic => {
                let c = Vec2::new(centre.dot(self.u), centre.dot(self.v));
                let e = self.extent(&axes);
                (c - e, c + e)
            }
            Projection::Perspective { position } => {
                // Light coordinates (u, v, depth) of the centre and the edges, and so of the
                // corners.
                let to_light = |d: Vec3| Vec3::new(d.dot(self.u), d.dot(self.v), d.dot(self.w));
                let c = to_light(centre - position);
                let a = axes.map(to_light);
                let corners: [Vec3; 8] = core::array::from_fn(|k| {
                    let s = |b: usize| if k & b == 0 { -1.0 } else { 1.0 };
                    c + s(1) * a[0] + s(2) * a[1] + s(4) * a[2]
                });
                // Points of the parallelepiped nearer than `z_clip` lie laterally too far out
                // to project inside the face, so clip there: a voxel straddling the light's
                // plane then gets its true footprint instead of the whole face.
                let reach = self.stored_extent();
                let radius = axes.iter().map(|a| a.length()).sum::<f32>();
                let z_clip = ((c.x.abs().max(c.y.abs()) - radius) / reach).max(1e-6 * radius);
                let mut lo = Vec2::splat(f32::INFINITY);
                let mut hi = Vec2::splat(f32::NEG_INFINITY);
                let mut add = |p: Vec3| {
                    let t = Vec2::new(p.x, p.y) / p.z;
                    lo = lo.min(t);
                    hi = hi.max(t);
                };
                if c.z - a[0].z.abs() - a[1].z.abs() - a[2].z.abs() >= z_clip {
                    // Every corner in front of the clip plane (all but the voxels around the
                    // light's own plane): no edge crosses it.
                    corners.into_iter().for_each(add);
                } else {
                    for (k, &p) in corners.iter().enumerate() {
                        if p.z >= z_clip {
                            add(p);
                        }
                        for bit in [1, 2, 4] {
                            let q = corners[k | bit];
                            if k & bit == 0 && (p.z - z_clip) * (q.z - z_clip) < 0.0 {
                                add(p + (q - p) * ((z_clip - p.z) / (q.z - p.z)));
                            }
                        }
                    }
                }
                if lo.x > hi.x {
                    return None;
                }
                (lo, hi)
            }
        };
        self.rect(lo, hi)
    }

    /// The largest plane coordinate, in magnitude, that the face stores (its edge plus any
    /// margin).
    fn stored_extent(&self) -> f32 {
        self.origin.abs().max((self.origin + self.size.as_vec2() * self.texel).abs()).max_element()
    }

    /// Whether a ball of `radius` around `d` (relative to the light; perspective faces) can
    /// reach the part of space this face stores, the pyramid over its plane rectangle, margin
    /// included. `false` means [`Face::footprint`] would find no texel whose ray crosses the
    /// ball: a cube face tests this before projecting a voxel's corners.
    #[must_use]
    pub fn may_touch(&self, d: Vec3, radius: f32) -> bool {
        let lo = self.origin;
        let hi = self.origin + self.size.as_vec2() * self.texel;
        let z = d.dot(self.w);
        // The four side planes through the light, `±(p − c)·z` against the plane coordinate
        // `p = (d·u, d·v)`; the ball must not lie wholly outside any of them.
        let (pu, pv) = (d.dot(self.u), d.dot(self.v));
        [(pu, lo.x, -1.0), (pu, hi.x, 1.0), (pv, lo.y, -1.0), (pv, hi.y, 1.0)].iter().all(|&(p, edge, side)| {
            // Outside means `side·(p − edge·z) > 0`; the plane's normal has length √(1 + edge²).
            side * (p - edge * z) <= radius * (1.0 + edge * edge).sqrt()
        }) && z >= -radius
    }

    /// Whether a ball of `radius` around `d` (relative to the light) lies so far inside this
    /// cube face's pyramid that no other face of the cube stores any of it, margins included.
    /// The faces share one layout, storing plane coordinates up to `e` (the face's edge plus its
    /// margin), so a point is in another face's store only where one of its plane coordinates
    /// on this face exceeds `1/e` of its depth. Most voxels of a cube pass this one test instead
    /// of a [`Face::may_touch`] for each of the six faces.
    #[must_use]
    pub fn holds_alone(&self, d: Vec3, radius: f32) -> bool {
        let e = 1.0 / self.stored_extent();
        // Inside the side planes `|p| = e·z` by `radius` (their normals have length √(1 + e²)).
        let (z, reach) = (d.dot(self.w), radius * (1.0 + e * e).sqrt());
        d.dot(self.u).abs() - e * z <= -reach && d.dot(self.v).abs() - e * z <= -reach
    }

    /// Half-extent along `u` and `v` of the parallelepiped `± a0 ± a1 ± a2` (orthographic faces).
    #[must_use]
    pub fn extent(&self, axes: &[Vec3; 3]) -> Vec2 {
        axes.iter().fold(Vec2::ZERO, |e, a| e + Vec2::new(a.dot(self.u).abs(), a.dot(self.v).abs()))
    }

    /// Texel rectangle `[x0, x1) × [y0, y1)` (clipped to the face) touched by the plane
    /// rectangle `[lo, hi]`; `None` when it misses the face.
    #[must_use]
    pub fn rect(&self, lo: Vec2, hi: Vec2) -> Option<[i32; 4]> {
        let floor = |p: Vec2| {
            let t = self.texel_coords(p);
            IVec2::new(floor(t.x), floor(t.y))
        };
        let a = floor(lo).max(IVec2::ZERO);
        let b = (floor(hi) + 1).min(self.size);
        (a.x < b.x && a.y < b.y).then_some([a.x, a.y, b.x, b.y])
    }
}

/// All faces of one light, and the coordinate along which its slabs are ordered.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct LightFrame {
    pub faces: Vec<Face>,
    /// Point light position (`None` for directional): depth is the distance to it.
    point: Option<Vec3>,
}

/// A texel count per side from a plane extent, growing the texel when `max_side` is exceeded.
fn fit(extent: Vec2, texel: f32, max_side: u32) -> (f32, IVec2) {
    let longest = extent.max_element().max(texel);
    let texel = texel.max(longest / max_side as f32);
    let size = (extent / texel).ceil().as_ivec2().max(IVec2::ONE);
    (texel, size)
}

impl LightFrame {
    /// A frame for a directional light travelling along `direction` that covers the
    /// parallelepipeds `boxes` (centre, half-edge vectors), with texels of `texel` world units
    /// (or `resolution` texels along the longer side), at most `max_side` per side.
    #[must_use]
    pub fn directional(
        direction: Vec3,
        boxes: &[(Vec3, [Vec3; 3])],
        texel: f32,
        resolution: Option<u32>,
        max_side: u32,
    ) -> Self {
        let w = direction.normalize();
        let (u, v) = w.any_orthonormal_pair();
        let mut lo = Vec2::splat(f32::INFINITY);
        let mut hi = Vec2::splat(f32::NEG_INFINITY);
        for (c, axes) in boxes {
            let p = Vec2::new(c.dot(u), c.dot(v));
            let e = axes.iter().fold(Vec2::ZERO, |e, a| e + Vec2::new(a.dot(u).abs(), a.dot(v).abs()));
            lo = lo.min(p - e);
            hi = hi.max(p + e);
        }
        let extent = (hi - lo).max(Vec2::splat(1e-6));
        let texel = resolution.map_or(texel, |n| extent.max_element() / n as f32);
        let (texel, size) = fit(extent, texel, max_side);
        let face = Face { projection: Projection::Orthographic, u, v, w, origin: lo, texel, size };
        Self { faces: vec![face], point: None }
    }

    /// A frame for a point light at `position` that covers `boxes`: one perspective face when
    /// they all lie within 60° of the axis towards their centre, else a cube. Texels subtend
    /// `texel` world units at the distance of the nearest box or at `near`, the distance to the
    /// nearest density inside them, whichever is farther (or `resolution` per side).
    #[must_use]
    pub fn point(
        position: Vec3,
        boxes: &[(Vec3, [Vec3; 3])],
        near: f32,
        texel: f32,
        resolution: Option<u32>,
        max_side: u32,
    ) -> Self {
        let corners = || {
            boxes.iter().flat_map(|(c, a)| {
                (0..8).map(move |k| {
                    let s = |b: i32| if k & b == 0 { -1.0 } else { 1.0 };
                    *c + s(1) * a[0] + s(2) * a[1] + s(4) * a[2]
                })
            })
        };
        // Distance to the nearest box (its world bounding box, 0 when the light is inside).
        let near = boxes
            .iter()
            .map(|(c, a)| {
                let half = a[0].abs() + a[1].abs() + a[2].abs();
                ((position - *c).abs() - half).max(Vec3::ZERO).length()
            })
            .fold(f32::INFINITY, f32::min)
            .max(near)
            .max(texel);
        let angular = texel / near;
        let centre = corners().fold(Vec3::ZERO, |s, x| s + x) / (8 * boxes.len()).max(1) as f32;
        let axis = (centre - position).normalize_or(Vec3::Z);
        let (u, v) = axis.any_orthonormal_pair();
        let probe = Face {
            projection: Projection::Perspective { position },
            u,
            v,
            w: axis,
            origin: Vec2::ZERO,
            texel: 1.0,
            size: IVec2::ONE,
        };
        let mut lo = Vec2::splat(f32::INFINITY);
        let mut hi = Vec2::splat(f32::NEG_INFINITY);
        let single = corners().all(|x| match probe.plane(x) {
            Some(p) if p.abs().max_element() <= MAX_HALF_ANGLE_TAN => {
                lo = lo.min(p);
                hi = hi.max(p);
                true
            }
            _ => false,
        });
        let faces = if single && lo.x <= hi.x {
            let extent = (hi - lo).max(Vec2::splat(1e-6));
            let t = resolution.map_or(angular, |n| extent.max_element() / n as f32);
            let (t, size) = fit(extent, t, max_side);
            vec![Face { origin: lo, texel: t, size, ..probe }]
        } else {
            let t = resolution.map_or(angular, |n| 2.0 / n as f32);
            let (t, _) = fit(Vec2::splat(2.0), t, max_side);
            let margin = CUBE_MARGIN_TEXELS * t;
            let (t, size) = fit(Vec2::splat(2.0 + 2.0 * margin), t, max_side);
            [Vec3::X, Vec3::NEG_X, Vec3::Y, Vec3::NEG_Y, Vec3::Z, Vec3::NEG_Z]
                .into_iter()
                .map(|w| {
                    let (u, v) = w.any_orthonormal_pair();
                    Face {
                        projection: Projection::Perspective { position },
                        u,
                        v,
                        w,
                        origin: Vec2::splat(-1.0 - margin),
                        texel: t,
                        size,
                    }
                })
                .collect()
        };
        Self { faces, point: Some(position) }
    }

    /// The coordinate slabs are ordered by: depth along the light's travel, or the distance
    /// from a point light.
    #[must_use]
    pub fn depth(&self, x: Vec3) -> f32 {
        match self.point {
            None => x.dot(self.faces[0].w),
            Some(p) => (x - p).length(),
        }
    }

    /// The face whose buffer holds the shadow at `x`: the only one, or the cube face of the
    /// dominant axis of `x − position`.
    #[must_use]
    pub(crate) fn face_of(&self, x: Vec3) -> usize {
        match self.point {
            Some(p) if self.faces.len() == 6 => {
                let d = x - p;
                let a = d.abs();
                if a.x >= a.y && a.x >= a.z {
                    usize::from(d.x < 0.0)
                } else if a.y >= a.z {
                    2 + usize::from(d.y < 0.0)
                } else {
                    4 + usize::from(d.z < 0.0)
                }
            }
            _ => 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use glam::Mat3;

    use super::*;
    use crate::kernel::tent3_line_integral;
    use crate::test_scenes::SplitMix64;

    /// A light inside the boxes gets texels `texel` wide at `near` (where the pass wants them:
    /// at a quantile of the density's distances), however far that is inside them; the boxes'
    /// distance (0) alone would size them at one texel from the light.
    #[test]
    fn texels_inside_the_boxes_are_sized_at_the_nearest_density() {
        let boxes = [(Vec3::ZERO, [Vec3::X, Vec3::Y, Vec3::Z])];
        let light = Vec3::new(0.1, -0.2, 0.3);
        for near in [0.2, 0.5, 1.5] {
            let frame = LightFrame::point(light, &boxes, near, 0.05, None, 4096);
            let face = &frame.faces[0];
            assert!(
                frame.faces.len() == 6 && (face.texel * near / 0.05 - 1.0).abs() < 1e-5,
                "near {near}: {}",
                face.texel
            );
        }
    }

    /// A cube face that `may_touch` rules out, or that is not the one face that `holds_alone`
    /// finds, holds nothing of the voxel: every texel ray of its footprint misses the kernel.
    /// And both rule some out, or they would save nothing.
    #[test]
    fn faces_ruled_out_receive_nothing() {
        let light = Vec3::new(0.1, -0.2, 0.3);
        let frame = LightFrame::point(light, &[(Vec3::ZERO, [Vec3::X, Vec3::Y, Vec3::Z])], 0.0, 0.05, Some(256), 4096);
        assert_eq!(frame.faces.len(), 6, "a light inside the box gets a cube");
        let mut rng = SplitMix64(0x5eed_0004);
        let (mut ruled_out, mut touched, mut alone) = (0, 0, 0);
        for _ in 0..400 {
            let x = light + Vec3::new(rng.symmetric(), rng.symmetric(), rng.symmetric());
            let axes = Mat3::from_diagonal(Vec3::new(rng.unit(), rng.unit(), rng.unit()) * 0.04 + 0.01);
            let cell = [axes.col(0), axes.col(1), axes.col(2)];
            let radius = cell.iter().map(|a| a.length()).sum();
            let owner = frame.face_of(x);
            let only = frame.faces[owner].holds_alone(x - light, radius).then_some(owner);
            alone += usize::from(only.is_some());
            for (fi, face) in frame.faces.iter().enumerate() {
                if only.is_none_or(|o| o == fi) && face.may_touch(x - light, radius) {
                    touched += 1;
                    continue;
                }
                ruled_out += 1;
                let Some(r) = face.footprint(x, cell) else { continue };
                for ty in r[1]..r[3] {
                    for tx in r[0]..r[2] {
                        let (o, dir, t_min) = face.texel_ray(IVec2::new(tx, ty), x);
                        let f = tent3_line_integral(axes.inverse() * (o - x), axes.inverse() * dir, t_min);
                        assert!(f == 0.0, "texel ({tx}, {ty}) of a face ruled out gets {f}");
                    }
                }
            }
        }
        assert!(ruled_out > 3 * touched, "{ruled_out} faces ruled out, {touched} kept");
        assert!(alone > 200, "{alone} of 400 voxels lie on one face alone");
    }
}
