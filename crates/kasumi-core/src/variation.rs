//! Scene variations: one scene parameter moved continuously, for stability studies.
//!
//! A splat method is accurate where its assumptions hold (optically thin cells, sources that
//! vary slowly across a cell, cells larger than a pixel) and breaks elsewhere. To chart where,
//! `kasumi study --sweep PARAM=from..to` renders a scene at a series of values of one
//! [`Param`] with each method and plots the error against the value. Each [`Param`] is a pure
//! function of a scene and a value ([`Param::apply`]); tests, the study and the viewer use the
//! same definitions.
//!
//! | parameter | value | what changes |
//! |---|---|---|
//! | [`Param::Tau`] | optical depth per cell | every volume's `density_scale`, by one factor, so the largest `γ·ρ·cell` over absorbing volumes equals the value |
//! | [`Param::DensityScale`] | factor | every volume's `density_scale` multiplied by the value |
//! | [`Param::LightAngle`] | degrees | one directional light (the scene's lights' total irradiance) travelling at this angle to the camera's forward axis, turned about the camera's right axis: 0 lights the side the camera sees (front-lit), 90 grazes, 180 comes straight at the camera (back-lit) |
//! | [`Param::Footprint`] | pixels per cell | the film, scaled so that the finest cell at the scene's centre spans this many pixels (the film is clamped to 4..=512 pixels a side, which keeps the converged reference to seconds) |
//! | [`Param::PointLight`] | cells | one point light on the line from the scene's centre towards its first light, this many of the finest cells outside the volumes' bounding box (negative: inside it); its intensity gives the centre the first light's irradiance |
//! | [`Param::Lights`] | count | the first light replaced by this many directional lights in a 30° cone around it, each with its share of the irradiance |
//! | [`Param::Overlap`] | fraction in `[0, 1]` | every volume moved towards the centre of all volumes' centres: 0 keeps the layout, 1 puts every centre on it (the boxes interpenetrate fully) |
//! | [`Param::CameraDistance`] | fraction | the camera moved along its line of sight to this fraction of its distance to the target: 1 keeps it, small values put it inside the medium |

use std::fmt;
use std::str::FromStr;

use glam::{Quat, Vec3};

use crate::error::ModelError;
use crate::scene::{Light, Scene};

/// A scene parameter that [`Param::apply`] sets (see the module's table).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Param {
    /// Optical depth per cell of the densest absorbing cell.
    Tau,
    /// Factor on every volume's density.
    DensityScale,
    /// Angle of one directional light to the camera's forward axis, degrees.
    LightAngle,
    /// Pixels spanned by the finest cell at the scene's centre.
    Footprint,
    /// Distance of a point light outside the volumes' bounds, in finest cells.
    PointLight,
    /// Number of directional lights sharing the first light's irradiance.
    Lights,
    /// How far the volumes move towards their common centre, 0 to 1.
    Overlap,
    /// Camera distance to its target as a fraction of the scene's.
    CameraDistance,
}

impl Param {
    /// Every parameter, in the module table's order.
    pub const ALL: [Self; 8] = [
        Self::Tau,
        Self::DensityScale,
        Self::LightAngle,
        Self::Footprint,
        Self::PointLight,
        Self::Lights,
        Self::Overlap,
        Self::CameraDistance,
    ];

    /// The name used on the command line and in files (`tau`, `light_angle`, …).
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Tau => "tau",
            Self::DensityScale => "density_scale",
            Self::LightAngle => "light_angle",
            Self::Footprint => "footprint",
            Self::PointLight => "point_light",
            Self::Lights => "lights",
            Self::Overlap => "overlap",
            Self::CameraDistance => "camera_distance",
        }
    }

    /// The axis label of a chart over this parameter.
    #[must_use]
    pub fn axis_label(self) -> &'static str {
        match self {
            Self::Tau => "optical depth per cell",
            Self::DensityScale => "density scale",
            Self::LightAngle => "light angle to the view (degrees; 0 front-lit, 180 back-lit)",
            Self::Footprint => "cell footprint (pixels)",
            Self::PointLight => "point light distance outside the bounds (cells; < 0 inside)",
            Self::Lights => "directional lights",
            Self::Overlap => "overlap of the volumes (0 as placed, 1 concentric)",
            Self::CameraDistance => "camera distance (fraction of the scene's)",
        }
    }

    /// True when the values are best spaced and charted on a log scale (ratios matter).
    #[must_use]
    pub fn is_logarithmic(self) -> bool {
        matches!(self, Self::Tau | Self::DensityScale | Self::Footprint | Self::CameraDistance)
    }

    /// `scene` with this parameter set to `value`. Fails when the scene lacks what the
    /// parameter changes (no absorbing volume for [`Param::Tau`], no light for the light
    /// parameters) or the value is out of range; the error names the parameter.
    pub fn apply(self, scene: &Scene, value: f32) -> Result<Scene, ModelError> {
        let field = format!("sweep.{}", self.name());
        if !value.is_finite() {
            return Err(ModelError::new(field, format!("{value} must be finite")));
        }
        let mut s = scene.clone();
        match self {
            Self::Tau => {
                let tau = max_tau_per_cell(scene);
                if tau <= 0.0 {
                    return Err(ModelError::new(field, "the scene has no absorbing density to scale"));
                }
                positive(&field, value)?;
                scale_densities(&mut s, value / tau);
            }
            Self::DensityScale => {
                if value < 0.0 {
                    return Err(ModelError::new(field, format!("{value} must be ≥ 0")));
                }
                scale_densities(&mut s, value);
            }
            Self::LightAngle => {
                let view = scene.view();
                let irradiance = total_irradiance(scene, &field)?;
                let direction = Quat::from_axis_angle(view.right, value.to_radians()) * view.forward;
                s.lights = vec![Light::Directional { direction: direction.normalize(), irradiance }];
            }
            Self::Footprint => {
                positive(&field, value)?;
                let now = cell_footprint_px(scene);
                if now <= 0.0 {
                    return Err(ModelError::new(field, "the scene's centre is behind the camera"));
                }
                let k = value / now;
                let side = |n: u32| ((n as f32 * k).round() as u32).clamp(4, 512);
                s.film.width = side(scene.film.width);
                s.film.height = side(scene.film.height);
            }
            Self::PointLight => {
                let first = *scene
                    .lights
                    .first()
                    .ok_or_else(|| ModelError::new(field.clone(), "the scene has no light to move"))?;
                let b = scene.bounds();
                let centre = 0.5 * (b.min + b.max);
                let (towards, _) = first.towards(centre);
                let half = 0.5 * (b.max - b.min);
                // Distance from the centre to the box's surface along `towards`.
                let exit = (half / towards.abs().max(Vec3::splat(1e-6))).min_element();
                let r = exit + value * finest_cell(scene);
                if r <= 0.0 {
                    return Err(ModelError::new(
                        field,
                        format!("{value} cells puts the light past the scene's centre"),
                    ));
                }
                let position = centre + r * towards;
                let intensity = first.incident(centre) * r * r;
                s.lights = vec![Light::Point { position, intensity }];
            }
            Self::Lights => {
                let n = value.round();
                if !(1.0..=64.0).contains(&n) {
                    return Err(ModelError::new(field, format!("{value} must be a count in 1..=64")));
                }
                let n = n as u32;
                let (direction, irradiance) = match scene.lights.first() {
                    Some(Light::Directional { direction, irradiance }) => (*direction, *irradiance),
                    Some(l @ Light::Point { .. }) => {
                        let b = scene.bounds();
                        let c = 0.5 * (b.min + b.max);
                        (-l.towards(c).0, l.incident(c))
                    }
                    None => return Err(ModelError::new(field, "the scene has no light to split")),
                };
                let axis = direction.any_orthonormal_vector();
                s.lights = (0..n)
                    .map(|k| {
                        let tilt = if n == 1 { 0.0 } else { 30f32.to_radians() };
                        let spin = std::f32::consts::TAU * k as f32 / n as f32;
                        let d =
                            Quat::from_axis_angle(direction, spin) * (Quat::from_axis_angle(axis, tilt) * direction);
                        Light::Directional { direction: d.normalize(), irradiance: irradiance / n as f32 }
                    })
                    .collect();
            }
            Self::Overlap => {
                if !(0.0..=1.0).contains(&value) {
                    return Err(ModelError::new(field, format!("{value} must be in [0, 1]")));
                }
                if scene.volumes.len() < 2 {
                    return Err(ModelError::new(field, "the scene has one volume: nothing can overlap"));
                }
                let centres: Vec<Vec3> = scene.volumes.iter().map(|v| v.transform.to_world(Vec3::splat(0.5))).collect();
                let mean = centres.iter().copied().sum::<Vec3>() / centres.len() as f32;
                for (v, c) in s.volumes.iter_mut().zip(centres) {
                    v.transform.translation += value * (mean - c);
                }
            }
            Self::CameraDistance => {
                positive(&field, value)?;
                let c = &mut s.camera;
                c.position = c.target + value * (c.position - c.target);
            }
        }
        Ok(s)
    }
}

impl fmt::Display for Param {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Param {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL.into_iter().find(|p| p.name() == s.trim()).ok_or_else(|| {
            let names: Vec<&str> = Self::ALL.iter().map(|p| p.name()).collect();
            format!("unknown parameter {s:?}: one of {}", names.join(", "))
        })
    }
}

/// `count` values from `from` to `to` (both included): geometric when the parameter
/// [`Param::is_logarithmic`] and both ends are positive, else evenly spaced; whole and
/// distinct for [`Param::Lights`].
#[must_use]
pub fn values(param: Param, from: f32, to: f32, count: u32) -> Vec<f32> {
    let count = count.max(1);
    if count == 1 {
        return vec![from];
    }
    let t = |k: u32| k as f32 / (count - 1) as f32;
    let mut v: Vec<f32> = if param.is_logarithmic() && from > 0.0 && to > 0.0 {
        (0..count).map(|k| from * (to / from).powf(t(k))).collect()
    } else {
        (0..count).map(|k| from + (to - from) * t(k)).collect()
    };
    if param == Param::Lights {
        // A count: whole numbers, each once.
        v.iter_mut().for_each(|x| *x = x.round());
        v.dedup();
    }
    v
}

/// The largest optical depth across one cell, `γ·density_scale·ρmax·cell edge` (the longest
/// edge of a cell), over the scene's absorbing volumes: the quantity the splat method's
/// first-order shading wants small.
#[must_use]
pub(crate) fn max_tau_per_cell(scene: &Scene) -> f32 {
    scene
        .volumes
        .iter()
        .filter(|v| scene.material_of(v).absorbs())
        .map(|v| {
            let g = scene.grid_of(v);
            let cell = v.transform.cell_size(g.dims()).max_element();
            scene.material_of(v).gamma * v.density_scale * g.max_density() * cell
        })
        .fold(0.0, f32::max)
}

/// The edge of the finest cell of any volume, world units.
#[must_use]
pub(crate) fn finest_cell(scene: &Scene) -> f32 {
    scene
        .volumes
        .iter()
        .map(|v| v.transform.cell_size(scene.grid_of(v).dims()).min_element())
        .fold(f32::INFINITY, f32::min)
}

/// Pixels spanned by the finest cell at the centre of the scene's bounds (0 when the centre
/// is behind a perspective camera).
#[must_use]
pub(crate) fn cell_footprint_px(scene: &Scene) -> f32 {
    footprint_px(scene, finest_cell(scene))
}

/// Pixels spanned by a length `cell` at the centre of the scene's bounds (0 when the centre is
/// behind a perspective camera).
pub(crate) fn footprint_px(scene: &Scene, cell: f32) -> f32 {
    let view = scene.view();
    let b = scene.bounds();
    let centre = 0.5 * (b.min + b.max);
    let z = (centre - view.position).dot(view.forward);
    let px = view.pixel_world_size(z);
    if px > 0.0 { cell / px } else { 0.0 }
}

fn scale_densities(scene: &mut Scene, k: f32) {
    for v in &mut scene.volumes {
        v.density_scale *= k;
    }
}

fn positive(field: &str, value: f32) -> Result<(), ModelError> {
    if value > 0.0 { Ok(()) } else { Err(ModelError::new(field, format!("{value} must be > 0"))) }
}

/// The sum of the lights' irradiance at the scene's centre.
fn total_irradiance(scene: &Scene, field: &str) -> Result<Vec3, ModelError> {
    if scene.lights.is_empty() {
        return Err(ModelError::new(field, "the scene has no light to turn"));
    }
    let b = scene.bounds();
    let centre = 0.5 * (b.min + b.max);
    Ok(scene.lights.iter().map(|l| l.incident(centre)).sum())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_scenes;

    #[test]
    fn tau_sets_the_densest_cell() {
        let scene = test_scenes::homogeneous_cube(32, 32);
        for tau in [0.01, 0.5, 8.0] {
            let s = Param::Tau.apply(&scene, tau).unwrap();
            assert!((max_tau_per_cell(&s) - tau).abs() < 1e-4 * tau.max(1.0), "{tau}");
        }
    }

    #[test]
    fn light_angle_zero_travels_with_the_camera_and_180_against_it() {
        let scene = test_scenes::homogeneous_cube(32, 32);
        let f = scene.view().forward;
        for (deg, dot) in [(0.0, 1.0), (90.0, 0.0), (180.0, -1.0)] {
            let s = Param::LightAngle.apply(&scene, deg).unwrap();
            let Light::Directional { direction, .. } = s.lights[0] else { panic!("directional") };
            assert!((direction.dot(f) - dot).abs() < 1e-5, "{deg}: {}", direction.dot(f));
        }
    }

    #[test]
    fn footprint_scales_the_film() {
        let scene = test_scenes::homogeneous_cube(64, 48);
        let s = Param::Footprint.apply(&scene, 2.0 * cell_footprint_px(&scene)).unwrap();
        assert_eq!((s.film.width, s.film.height), (128, 96));
    }

    #[test]
    fn point_light_sits_at_the_asked_distance_with_the_same_irradiance() {
        let scene = test_scenes::homogeneous_cube(32, 32);
        let b = scene.bounds();
        let c = 0.5 * (b.min + b.max);
        for cells in [-2.0, 0.5, 1.0, 40.0] {
            let s = Param::PointLight.apply(&scene, cells).unwrap();
            let Light::Point { position, .. } = s.lights[0] else { panic!("point") };
            let inside = (position.cmpge(b.min) & position.cmple(b.max)).all();
            assert_eq!(inside, cells < 0.0, "{cells}");
            assert!((s.lights[0].incident(c) - scene.lights[0].incident(c)).abs().max_element() < 1e-3);
        }
    }

    #[test]
    fn lights_share_the_irradiance() {
        let scene = test_scenes::homogeneous_cube(32, 32);
        let s = Param::Lights.apply(&scene, 5.0).unwrap();
        assert_eq!(s.lights.len(), 5);
        let sum: Vec3 = s.lights.iter().map(|l| l.incident(Vec3::ZERO)).sum();
        assert!((sum - scene.lights[0].incident(Vec3::ZERO)).abs().max_element() < 1e-4);
    }

    #[test]
    fn names_round_trip_and_values_space_as_documented() {
        for p in Param::ALL {
            assert_eq!(p.name().parse::<Param>(), Ok(p));
        }
        assert!("nope".parse::<Param>().unwrap_err().contains("light_angle"));
        let v = values(Param::Tau, 0.01, 1.0, 3);
        assert!((v[1] - 0.1).abs() < 1e-6);
        assert_eq!(values(Param::LightAngle, 0.0, 180.0, 3), vec![0.0, 90.0, 180.0]);
        assert_eq!(values(Param::Lights, 1.0, 8.0, 4), vec![1.0, 3.0, 6.0, 8.0]);
    }

    #[test]
    fn bad_values_and_missing_parts_are_named() {
        let scene = test_scenes::homogeneous_cube(32, 32);
        assert!(Param::Overlap.apply(&scene, 0.5).unwrap_err().to_string().contains("one volume"));
        assert!(Param::Tau.apply(&scene, -1.0).unwrap_err().to_string().contains("sweep.tau"));
        assert!(Param::Lights.apply(&scene, 0.0).is_err());
        assert!(Param::CameraDistance.apply(&scene, f32::NAN).is_err());
    }
}
