//! Lightning: a branching discharge channel of emissive cylinder segments.
//!
//! The seed paper (Ota et al. 2002, §3 and Fig. 7) draws a bolt as ~300 cylindrical 3D textures
//! with a high emission, no diffuse or specular term and additive blending, mixed with a cloud.
//! Here every segment is an instance of *one* shared cylinder template (a Gaussian radial
//! profile, constant along the axis), whose box spans the segment exactly: the zero-padded
//! trilinear field ramps down over half a cell past each end, so two collinear segments that
//! meet at a joint sum to a seamless channel. The material is [`MaterialKind::Emissive`]:
//! emission `γ·ρ·Ie` per unit length, no extinction, no shadow (docs/model.md §2.2), which additive
//! blending computes exactly.
//!
//! The path is a *stepped leader* random walk (the model behind most procedural lightning, e.g.
//! Reed and Wyvill, "Visual simulation of lightning", SIGGRAPH 1994): each step keeps part of
//! the previous direction, leans towards the ground and turns by a random amount, and at each
//! step of a channel a side branch forks off with [`Params::branch_probability`]. The main
//! channel walks from [`Params::start`] until it reaches the ground; branches (and their own
//! branches) then grow until the segment budget is spent, so the bolt has exactly
//! [`Params::segments`] segments. A branch of order `k` is `branch_brightness^k` as bright
//! as the main channel.
//!
//! Optionally [`Params::point_lights`] point lights sit along the main channel, evenly spaced,
//! sharing [`Params::light_intensity`]: that is how the bolt lights a cloud around it (the
//! emissive segments themselves cast no light on other volumes in this model).

use std::collections::VecDeque;
use std::sync::Arc;

use glam::{Quat, UVec3, Vec3};
use kasumi_core::scene::{Grid, Light, MAX_COORDINATE, Material, MaterialKind, Transform, Volume, check_coordinate};
use kasumi_core::{ModelError, Scene};
use serde::{Deserialize, Serialize};

use crate::noise::{self, Rng};

/// Parameters of the bolt; `Default` is the paper's (287 segments).
///
/// World units are hectometres, like the cloud's: the default bolt leaves the base of the
/// default cloud at 1 km and strikes the ground at `y = 0`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Params {
    /// Seed of every random choice.
    pub seed: u64,
    /// Exact number of segments (main channel plus branches).
    pub segments: u32,
    /// Where the main channel starts (the cloud base), world units.
    pub start: Vec3,
    /// Height of the ground, where the main channel ends.
    pub ground_y: f32,
    /// Length of one step (segment), world units.
    pub step_length: f32,
    /// Random turn per step, as the length of the random vector added to the unit direction.
    pub tortuosity: f32,
    /// Share of the previous direction kept at each step, `[0, 1]`; the rest leans downwards.
    pub persistence: f32,
    /// Probability that a step of any channel forks a side branch.
    pub branch_probability: f32,
    /// Brightness of a branch relative to its parent, `[0, 1]`.
    pub branch_brightness: f32,
    /// Mean length of a branch in steps.
    pub branch_steps: f32,
    /// Radius of a segment's box, world units (the glow's Gaussian σ is a third of it).
    pub radius: f32,
    /// Cells across a segment's template; it has half as many along its axis.
    pub template_resolution: u32,
    /// `γ` of the emissive material: emission per unit length is `γ·ρ·emission`.
    pub gamma: f32,
    /// Emitted radiance per unit `γρ` length, linear RGB.
    pub emission: Vec3,
    /// Number of point lights along the main channel (0: the bolt lights nothing).
    pub point_lights: u32,
    /// Radiant intensity shared by the point lights, linear RGB.
    pub light_intensity: Vec3,
}

/// The paper's segment count.
pub const PAPER_SEGMENTS: u32 = 287;

impl Default for Params {
    fn default() -> Self {
        Self {
            seed: 7,
            segments: PAPER_SEGMENTS,
            start: Vec3::new(1.0, 10.5, 1.0),
            ground_y: 0.0,
            step_length: 0.12,
            tortuosity: 0.6,
            persistence: 0.3,
            branch_probability: 0.1,
            branch_brightness: 0.45,
            branch_steps: 8.0,
            radius: 0.06,
            template_resolution: 8,
            gamma: 1.0,
            emission: Vec3::new(6.0, 7.0, 10.0),
            point_lights: 0,
            light_intensity: Vec3::new(300.0, 330.0, 400.0),
        }
    }
}

/// One straight piece of the channel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    /// Start point.
    pub a: Vec3,
    /// End point.
    pub b: Vec3,
    /// Branch order: 0 for the main channel.
    pub order: u32,
}

/// A channel still to grow: where it starts, its heading, its order and its step budget.
struct Tip {
    at: Vec3,
    dir: Vec3,
    order: u32,
    steps: u32,
}

impl Params {
    /// Checks every field; the error names it (`lightning.segments`) and the valid range.
    pub fn validate(&self) -> Result<(), ModelError> {
        noise::count("lightning.segments", self.segments, 1, 1_000_000)?;
        check_coordinate("lightning.start", self.start)?;
        if !(self.ground_y >= -MAX_COORDINATE && self.ground_y < self.start.y) {
            return Err(ModelError::new(
                "lightning.ground_y",
                format!("{} must be ≥ −{MAX_COORDINATE:e} and below start.y = {}", self.ground_y, self.start.y),
            ));
        }
        noise::length("lightning.step_length", self.step_length)?;
        noise::within("lightning.tortuosity", self.tortuosity, 0.0, 10.0)?;
        noise::within("lightning.persistence", self.persistence, 0.0, 1.0)?;
        noise::within("lightning.branch_probability", self.branch_probability, 0.0, 1.0)?;
        noise::within("lightning.branch_brightness", self.branch_brightness, 0.0, 1.0)?;
        noise::within("lightning.branch_steps", self.branch_steps, 1.0, 1e6)?;
        noise::length("lightning.radius", self.radius)?;
        noise::count("lightning.template_resolution", self.template_resolution, 2, 64)?;
        noise::non_negative("lightning.gamma", self.gamma)?;
        noise::non_negative_rgb("lightning.emission", self.emission)?;
        noise::count("lightning.point_lights", self.point_lights, 0, 1024)?;
        noise::non_negative_rgb("lightning.light_intensity", self.light_intensity)
    }

    /// One step from `dir`: keep `persistence` of it, lean the rest downwards, turn randomly.
    fn turn(&self, dir: Vec3, down: Vec3, rng: &mut Rng) -> Vec3 {
        let d = self.persistence * dir + (1.0 - self.persistence) * down + self.tortuosity * rng.unit_vector();
        // A turn that cancels the heading exactly is vanishingly rare; keep going straight then.
        d.try_normalize().unwrap_or(dir)
    }

    /// The channel: the main channel (order 0) first, then the branches in the order they
    /// grew; exactly [`Params::segments`] segments.
    pub fn channel(&self) -> Result<Vec<Segment>, ModelError> {
        self.validate()?;
        let mut rng = Rng::new(self.seed);
        let budget = self.segments as usize;
        let mut segments = Vec::with_capacity(budget);
        let mut pending = VecDeque::new();

        // The main channel walks until it reaches the ground.
        let (mut at, mut dir) = (self.start, -Vec3::Y);
        while at.y > self.ground_y {
            if segments.len() == budget {
                return Err(ModelError::new(
                    "lightning.segments",
                    format!(
                        "{budget} segments end {:.2} units above the ground; raise segments or step_length",
                        at.y - self.ground_y
                    ),
                ));
            }
            dir = self.turn(dir, -Vec3::Y, &mut rng);
            let mut b = at + self.step_length * dir;
            if b.y < self.ground_y {
                // The last step ends on the ground.
                b = at + dir * ((at.y - self.ground_y) / -dir.y);
            }
            self.maybe_fork(&mut pending, b, dir, 0, &mut rng);
            segments.push(Segment { a: at, b, order: 0 });
            at = b;
        }
        let main = segments.len();

        // Branches grow breadth-first until the budget is spent; when none is pending, a new
        // one forks from a random point of the main channel.
        while segments.len() < budget {
            let mut tip = match pending.pop_front() {
                Some(t) => t,
                None => {
                    let s = segments[rng.below(main)];
                    self.branch_from(s.b, (s.b - s.a).normalize(), 0, &mut rng)
                }
            };
            // Branches lean sideways as much as down: their "down" is their own start heading
            // pulled halfway to the ground.
            let lean = (tip.dir - Vec3::Y).normalize();
            while tip.steps > 0 && segments.len() < budget {
                tip.dir = self.turn(tip.dir, lean, &mut rng);
                let b = tip.at + self.step_length * tip.dir;
                if b.y < self.ground_y {
                    break;
                }
                self.maybe_fork(&mut pending, b, tip.dir, tip.order, &mut rng);
                segments.push(Segment { a: tip.at, b, order: tip.order });
                tip.at = b;
                tip.steps -= 1;
            }
        }
        Ok(segments)
    }

    /// With [`Params::branch_probability`], queues a branch forking at `at` off a channel of
    /// `order` heading `dir`.
    fn maybe_fork(&self, pending: &mut VecDeque<Tip>, at: Vec3, dir: Vec3, order: u32, rng: &mut Rng) {
        if rng.unit() < self.branch_probability {
            let tip = self.branch_from(at, dir, order, rng);
            pending.push_back(tip);
        }
    }

    /// A branch of order `order + 1` leaving `at` about 30–60° off `dir`, with a geometric
    /// number of steps of mean [`Params::branch_steps`].
    fn branch_from(&self, at: Vec3, dir: Vec3, order: u32, rng: &mut Rng) -> Tip {
        let side = dir.cross(rng.unit_vector()).try_normalize().unwrap_or_else(|| dir.any_orthonormal_vector());
        let dir = (dir + side * rng.range(0.6, 1.7)).normalize();
        let steps = (-(1.0 - rng.unit()).ln() * self.branch_steps).ceil().max(1.0) as u32;
        Tip { at, dir, order: order + 1, steps }
    }

    /// The shared cylinder: a Gaussian radial profile (σ a third of the box's half width,
    /// clamped to zero at the box's side), constant along z, `res × res × res/2` cells.
    fn template(&self) -> Result<Grid, ModelError> {
        let res = self.template_resolution;
        let dims = UVec3::new(res, res, (res / 2).max(1));
        Grid::from_fn(dims, |u| {
            let r = (2.0 * (u.truncate() - 0.5)).length();
            if r >= 1.0 { 0.0 } else { (-4.5 * r * r).exp() }
        })
        .map_err(|e| e.within("lightning.template"))
    }

    /// The bolt's material.
    #[must_use]
    pub fn material(&self) -> Material {
        Material {
            name: "lightning".into(),
            gamma: self.gamma,
            kind: MaterialKind::Emissive,
            emission: self.emission,
            attenuation: None,
        }
    }

    /// Appends the bolt to `scene`: its template, its material, one volume per segment and
    /// the optional point lights.
    pub fn append_to(&self, scene: &mut Scene) -> Result<(), ModelError> {
        let segments = self.channel()?;
        let grid = scene.grids.len();
        scene.grids.push(Arc::new(self.template()?));
        let material = scene.materials.len();
        scene.materials.push(self.material());
        for (i, s) in segments.iter().enumerate() {
            let axis = s.b - s.a;
            let size = Vec3::new(2.0 * self.radius, 2.0 * self.radius, axis.length().max(1e-6));
            let rotation = Quat::from_rotation_arc(Vec3::Z, axis.normalize_or(Vec3::Z));
            scene.volumes.push(Volume {
                name: format!("lightning#{i}"),
                grid,
                material,
                transform: Transform::centred(0.5 * (s.a + s.b), size, rotation),
                density_scale: self.branch_brightness.powi(s.order as i32),
            });
        }
        let main: Vec<&Segment> = segments.iter().filter(|s| s.order == 0).collect();
        let n = self.point_lights as usize;
        for k in 0..n {
            // Evenly spaced over the main channel, at the midpoints of n equal spans.
            let s = main[((2 * k + 1) * main.len() / (2 * n)).min(main.len() - 1)];
            scene.lights.push(Light::Point { position: 0.5 * (s.a + s.b), intensity: self.light_intensity / n as f32 });
        }
        Ok(())
    }
}
