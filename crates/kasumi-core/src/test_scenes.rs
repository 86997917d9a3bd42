//! Small deterministic scenes shared by the tests and benches of every renderer.
//!
//! Each scene is built from constants (and, for the random ones, a fixed-seed generator), so
//! two calls give identical scenes. They are kept small — at most 64³ cells per scene and
//! meant for images up to 256×256 — so that the converged reference renders them in seconds.
//! Validation scenes use no ambient light unless they test it ([`phong_sphere`]).
//!
//! | scene | what it exercises |
//! |---|---|
//! | [`homogeneous_cube`] | closed-form single scattering, isotropic, orthographic view |
//! | [`hg_medium`] | the same with Henyey–Greenstein and an oblique light |
//! | [`overlapping_spheres`] | interpenetrating rotated boxes, several phase materials, an attenuation curve |
//! | [`emissive_in_scattering`] | a non-absorbing emissive volume inside a scattering one |
//! | [`point_light`] | a point light with a volume behind it (finite shadow segments) |
//! | [`gaussian_blob`] | the same blob alone, empty space around it in its box (lights and cameras inside the bounds) |
//! | [`phong_sphere`] | Phong voxels with gradient normals and ambient |
//! | [`thin_voxels`] | many thin, rotated boxes (cells much thinner than wide) |
//! | [`asymmetric_two_lights`] | an asymmetric analytic field lit by two lights (mirrored axes show) |
//! | [`many_boxes`] | any number of small overlapping spheres (the 100,000-box stress scene) |
//! | [`field_in_rotated_box`] | any grid in a rotated box, HG medium, oblique light (the convergence and mip-level scenes) |

use std::sync::Arc;

use glam::{Quat, UVec3, Vec3};

use crate::procedural;
use crate::scene::{
    AttenuationCurve, Camera, Film, Grid, Light, Material, MaterialKind, Phase, Projection, Scene, TemperatureMap,
    Transform, Volume,
};

/// The eight validation scenes of the module table, by name, at `width × height`: the set the
/// splat-against-reference table and the error prediction are measured on.
#[must_use]
pub fn core(width: u32, height: u32) -> Vec<(&'static str, Scene)> {
    vec![
        ("homogeneous_cube", homogeneous_cube(width, height)),
        ("hg_medium", hg_medium(width, height)),
        ("overlapping_spheres", overlapping_spheres(width, height)),
        ("emissive_in_scattering", emissive_in_scattering(width, height)),
        ("point_light", point_light(width, height)),
        ("phong_sphere", phong_sphere(width, height)),
        ("thin_voxels", thin_voxels(width, height)),
        ("asymmetric_two_lights", asymmetric_two_lights(width, height)),
    ]
}

/// The homogeneous-cube family of the closed-form tests: a unit cube of constant density 1
/// centred at the origin, one directional light, and an orthographic camera on +z looking
/// along −z whose image spans 1.25 world units vertically.
#[derive(Clone, Debug, PartialEq)]
pub struct HomogeneousCube {
    /// Grid resolution (the zero-padded fade is half a cell of this wide).
    pub dims: UVec3,
    /// Extinction per unit density (the cube's σt).
    pub gamma: f32,
    /// Single-scattering albedo.
    pub albedo: Vec3,
    /// Phase function.
    pub phase: Phase,
    /// Direction the light travels (unit).
    pub light_direction: Vec3,
    /// Irradiance of the light.
    pub irradiance: Vec3,
}

impl Default for HomogeneousCube {
    /// 32³ cells, σt = 2, albedo 0.8, isotropic, light travelling along −y.
    fn default() -> Self {
        Self {
            dims: UVec3::splat(32),
            gamma: 2.0,
            albedo: Vec3::splat(0.8),
            phase: Phase::Isotropic,
            light_direction: Vec3::NEG_Y,
            irradiance: Vec3::new(1.0, 0.9, 0.8),
        }
    }
}

impl HomogeneousCube {
    /// The scene at `width × height`.
    #[must_use]
    pub fn scene(&self, width: u32, height: u32) -> Scene {
        let grid = procedural::constant_box(self.dims, 1.0).expect("constant density 1 is valid");
        let material = phase_material("medium", self.gamma, self.albedo, self.phase);
        let camera = Camera {
            position: Vec3::new(0.0, 0.0, 3.0),
            target: Vec3::ZERO,
            up: Vec3::Y,
            projection: Projection::Orthographic { height: 1.25 },
        };
        let mut s = empty_scene(camera, width, height);
        s.grids.push(Arc::new(grid));
        s.materials.push(material);
        s.volumes.push(volume("cube", 0, 0, Transform::centred(Vec3::ZERO, Vec3::ONE, Quat::IDENTITY)));
        s.lights.push(Light::Directional { direction: self.light_direction, irradiance: self.irradiance });
        s
    }
}

/// [`HomogeneousCube::default`]: isotropic scattering, light from the top, view along −z.
#[must_use]
pub fn homogeneous_cube(width: u32, height: u32) -> Scene {
    HomogeneousCube::default().scene(width, height)
}

/// A homogeneous cube of Henyey–Greenstein medium (g = 0.6) lit obliquely from above and
/// behind, so the camera sees it at θ = 45° from forward scattering.
#[must_use]
pub fn hg_medium(width: u32, height: u32) -> Scene {
    HomogeneousCube {
        phase: Phase::HenyeyGreenstein { g: 0.6 },
        light_direction: Vec3::new(0.0, -1.0, 1.0).normalize(),
        ..HomogeneousCube::default()
    }
    .scene(width, height)
}

/// Five interpenetrating, rotated and differently sized smooth spheres (16³ each) of three
/// materials — isotropic, HG with an attenuation curve, and the Rayleigh/HG cloud blend —
/// under one directional light, perspective view.
#[must_use]
pub fn overlapping_spheres(width: u32, height: u32) -> Scene {
    let mut s = empty_scene(perspective(Vec3::new(0.2, 0.4, 3.2), Vec3::ZERO, 35.0), width, height);
    s.grids.push(Arc::new(procedural::smooth_sphere(UVec3::splat(16), 0.48, 0.25, 1.0).expect("valid sphere")));
    s.materials.push(phase_material("iso", 3.0, Vec3::splat(0.9), Phase::Isotropic));
    let mut hg = phase_material("hg", 4.0, Vec3::new(0.9, 0.75, 0.6), Phase::HenyeyGreenstein { g: 0.5 });
    hg.attenuation = Some(AttenuationCurve { points: vec![(0.0, 0.0), (0.5, 0.2), (1.0, 0.6)] });
    s.materials.push(hg);
    s.materials.push(phase_material(
        "cloud",
        2.5,
        Vec3::new(0.7, 0.8, 0.95),
        Phase::RayleighHg { rayleigh_weight: 0.3, g: 0.7 },
    ));
    let spheres = [
        (Vec3::new(-0.3, 0.0, 0.0), Vec3::splat(1.0), Vec3::ZERO, 0),
        (Vec3::new(0.35, 0.15, 0.1), Vec3::new(0.8, 0.7, 0.9), Vec3::new(20.0, 35.0, 0.0), 1),
        (Vec3::new(0.05, -0.35, 0.25), Vec3::new(0.6, 0.6, 0.6), Vec3::new(0.0, 0.0, 45.0), 2),
        (Vec3::new(0.1, 0.4, -0.3), Vec3::new(0.9, 0.5, 0.7), Vec3::new(10.0, 60.0, 30.0), 2),
        (Vec3::new(-0.15, 0.1, 0.35), Vec3::new(0.4, 0.4, 0.4), Vec3::ZERO, 1),
    ];
    for (k, (centre, size, euler, material)) in spheres.into_iter().enumerate() {
        let t = Transform::centred(centre, size, Transform::rotation_from_euler_deg(euler));
        s.volumes.push(volume(&format!("sphere{k}"), 0, material, t));
    }
    s.lights.push(Light::Directional {
        direction: Vec3::new(-0.4, -1.0, -0.3).normalize(),
        irradiance: Vec3::new(3.0, 2.8, 2.5),
    });
    s
}

/// A non-absorbing emissive Gaussian blob (γ = 6, Ie = (1, 0.5, 0.2)) inside a larger
/// scattering box of constant density (σt = 1.5, albedo 0.8): the emission is attenuated by
/// the box but casts no shadow and takes nothing out of the eye ray.
#[must_use]
pub fn emissive_in_scattering(width: u32, height: u32) -> Scene {
    let mut s = empty_scene(perspective(Vec3::new(0.0, 0.5, 3.0), Vec3::ZERO, 35.0), width, height);
    s.grids.push(Arc::new(procedural::constant_box(UVec3::splat(16), 1.0).expect("valid box")));
    s.grids.push(Arc::new(procedural::gaussian_blob(UVec3::splat(16), 0.18, 1.0).expect("valid blob")));
    s.materials.push(phase_material("medium", 1.5, Vec3::splat(0.8), Phase::Isotropic));
    s.materials.push(Material {
        name: "glow".into(),
        gamma: 6.0,
        kind: MaterialKind::Emissive,
        emission: Vec3::new(1.0, 0.5, 0.2),
        attenuation: None,
    });
    s.volumes.push(volume("box", 0, 0, Transform::centred(Vec3::ZERO, Vec3::ONE, Quat::IDENTITY)));
    s.volumes.push(volume(
        "glow",
        1,
        1,
        Transform::centred(Vec3::new(0.1, -0.05, 0.0), Vec3::splat(0.5), Quat::from_rotation_y(0.4)),
    ));
    s.lights.push(Light::Directional { direction: Vec3::NEG_Y, irradiance: Vec3::splat(1.5) });
    s
}

/// A Gaussian blob (24³, HG g = 0.3) lit by a point light between it and a dense slab behind
/// the light: the slab must not shadow the blob (shadow rays end at the light).
#[must_use]
pub fn point_light(width: u32, height: u32) -> Scene {
    let mut s = empty_scene(perspective(Vec3::new(0.6, 0.3, 3.5), Vec3::new(0.6, 0.0, 0.0), 40.0), width, height);
    s.grids.push(Arc::new(procedural::gaussian_blob(UVec3::splat(24), 0.2, 1.0).expect("valid blob")));
    s.grids.push(Arc::new(procedural::constant_box(UVec3::new(4, 16, 16), 1.0).expect("valid box")));
    s.materials.push(phase_material("blob", 4.0, Vec3::splat(0.9), Phase::HenyeyGreenstein { g: 0.3 }));
    s.materials.push(phase_material("slab", 8.0, Vec3::new(0.5, 0.6, 0.8), Phase::Isotropic));
    s.volumes.push(volume("blob", 0, 0, Transform::centred(Vec3::ZERO, Vec3::ONE, Quat::IDENTITY)));
    s.volumes.push(volume(
        "slab",
        1,
        1,
        Transform::centred(Vec3::new(1.6, 0.0, 0.0), Vec3::new(0.2, 1.2, 1.2), Quat::IDENTITY),
    ));
    s.lights.push(Light::Point { position: Vec3::new(1.0, 0.3, 0.2), intensity: Vec3::new(1.0, 0.9, 0.7) });
    s
}

/// [`point_light`]'s Gaussian blob alone in its unit box at the origin, its point light
/// outside the box, the camera aimed at the blob's centre: the density falls to 4% of its
/// peak at the box's faces, so a light or a camera can sit inside the bounds in nearly empty
/// space.
#[must_use]
pub fn gaussian_blob(width: u32, height: u32) -> Scene {
    let mut s = point_light(width, height);
    s.volumes.truncate(1);
    s.camera.position = Vec3::new(0.0, 0.3, 3.5);
    s.camera.target = Vec3::ZERO;
    s
}

/// A dense smooth sphere (32³, γ = 20) of Phong voxels (`Kd` = (0.8, 0.5, 0.3), `Ks` = 0.4,
/// shininess 20) with normals from the density gradient, one directional light and a small
/// ambient term.
#[must_use]
pub fn phong_sphere(width: u32, height: u32) -> Scene {
    let mut s = empty_scene(perspective(Vec3::new(0.0, 0.0, 3.0), Vec3::ZERO, 30.0), width, height);
    s.grids.push(Arc::new(procedural::smooth_sphere(UVec3::splat(32), 0.45, 0.15, 1.0).expect("valid sphere")));
    s.materials.push(Material {
        name: "phong".into(),
        gamma: 20.0,
        kind: MaterialKind::Phong { kd: Vec3::new(0.8, 0.5, 0.3), ks: Vec3::splat(0.4), shininess: 20.0 },
        emission: Vec3::ZERO,
        attenuation: None,
    });
    s.volumes.push(volume("sphere", 0, 0, Transform::centred(Vec3::ZERO, Vec3::ONE, Quat::from_rotation_x(0.3))));
    s.lights
        .push(Light::Directional { direction: Vec3::new(-0.5, -0.7, -0.5).normalize(), irradiance: Vec3::splat(2.0) });
    s.ambient = Vec3::splat(0.05);
    s
}

/// 48 thin plates (8×1×8 cells, 0.5 × 0.02 × 0.5 world units, so cells are 3× thinner than
/// wide) at random positions and orientations (fixed seed), isotropic, one light.
#[must_use]
pub fn thin_voxels(width: u32, height: u32) -> Scene {
    let mut s = empty_scene(perspective(Vec3::new(0.0, 0.3, 3.0), Vec3::ZERO, 35.0), width, height);
    s.grids.push(Arc::new(procedural::constant_box(UVec3::new(8, 1, 8), 1.0).expect("valid box")));
    s.materials.push(phase_material("plate", 25.0, Vec3::splat(0.85), Phase::Isotropic));
    let mut rng = SplitMix64(0x5eed_0001);
    for k in 0..48 {
        let centre = Vec3::new(rng.symmetric(), rng.symmetric(), rng.symmetric()) * 0.55;
        let euler = Vec3::new(rng.unit(), rng.unit(), rng.unit()) * 180.0;
        let t = Transform::centred(centre, Vec3::new(0.5, 0.02, 0.5), Transform::rotation_from_euler_deg(euler));
        s.volumes.push(volume(&format!("plate{k}"), 0, 0, t));
    }
    s.lights
        .push(Light::Directional { direction: Vec3::new(0.3, -1.0, -0.2).normalize(), irradiance: Vec3::splat(2.0) });
    s
}

/// The [`procedural::asymmetric`] field at 32³ in a slightly rotated, non-cubic box, lit by
/// a warm directional light from the upper left and a cool point light at the lower right
/// front.
#[must_use]
pub fn asymmetric_two_lights(width: u32, height: u32) -> Scene {
    let mut s = empty_scene(perspective(Vec3::new(0.3, 0.4, 3.0), Vec3::ZERO, 35.0), width, height);
    s.grids.push(Arc::new(procedural::asymmetric_field(UVec3::splat(32), 1.0).expect("valid field")));
    s.materials.push(phase_material("field", 8.0, Vec3::splat(0.9), Phase::HenyeyGreenstein { g: 0.2 }));
    s.volumes.push(volume(
        "field",
        0,
        0,
        Transform::centred(Vec3::ZERO, Vec3::new(1.3, 1.0, 0.8), Quat::from_rotation_y(0.25)),
    ));
    s.lights.push(Light::Directional {
        direction: Vec3::new(0.6, -0.7, -0.2).normalize(),
        irradiance: Vec3::new(2.0, 1.6, 1.1),
    });
    s.lights.push(Light::Point { position: Vec3::new(0.9, -0.7, 0.9), intensity: Vec3::new(0.4, 0.6, 1.0) });
    s
}

/// [`many_boxes`] glowing: the spheres' cells carry temperatures of 1200–2400 K under a
/// temperature-mapped material (an explosion's particles in miniature).
#[must_use]
pub fn glowing_boxes(count: usize, width: u32, height: u32) -> Scene {
    let mut s = many_boxes(count, width, height);
    let g = &s.grids[0];
    let kelvin = (0..g.len()).map(|i| 1200.0 + 150.0 * (i % 9) as f32).collect();
    s.grids[0] = Arc::new(Grid::clone(g).with_temperature(kelvin).expect("valid temperatures"));
    let map = TemperatureMap { ignition_kelvin: 1000.0, peak_kelvin: 2000.0, intensity: 3.0 };
    s.materials[0].kind = MaterialKind::Temperature { map };
    s.materials[0].emission = Vec3::ONE;
    s
}

/// `count` small overlapping smooth spheres (one shared 8³ grid) scattered through an
/// ellipsoidal cloud of radii (1.6, 0.8, 1.0), sizes 0.05–0.15, random rotations (fixed
/// seed), isotropic with γ scaled so the cloud's optical depth stays about 3 whatever `count`;
/// one directional light, perspective view. `many_boxes(100_000, 160, 120)` is the stress
/// scene of the reference's performance note.
#[must_use]
pub fn many_boxes(count: usize, width: u32, height: u32) -> Scene {
    let mut s = empty_scene(perspective(Vec3::new(0.0, 0.5, 4.5), Vec3::ZERO, 45.0), width, height);
    s.grids.push(Arc::new(procedural::smooth_sphere(UVec3::splat(8), 0.5, 0.3, 1.0).expect("valid sphere")));
    let radii = Vec3::new(1.6, 0.8, 1.0);
    // Mean sphere volume ≈ 0.3·size³ (smooth falloff), mean size³ ≈ 0.002: the density of
    // spheres times their mean optical chord gives τ ≈ count·0.0006·γ·2/(4.19·1.28).
    let gamma = 3.0 * (4.19 * radii.x * radii.y * radii.z) / (count.max(1) as f32 * 0.0012);
    s.materials.push(phase_material("puff", gamma.min(1.0e4), Vec3::splat(0.9), Phase::Isotropic));
    let mut rng = SplitMix64(0x5eed_0002);
    for k in 0..count {
        let p = loop {
            let p = Vec3::new(rng.symmetric(), rng.symmetric(), rng.symmetric());
            if p.length_squared() <= 1.0 {
                break p;
            }
        };
        let size = 0.05 + 0.1 * rng.unit();
        let euler = Vec3::new(rng.unit(), rng.unit(), rng.unit()) * 360.0;
        let t = Transform::centred(p * radii, Vec3::splat(size), Transform::rotation_from_euler_deg(euler));
        s.volumes.push(volume(&format!("puff{k}"), 0, 0, t));
    }
    s.lights
        .push(Light::Directional { direction: Vec3::new(-0.3, -1.0, -0.2).normalize(), irradiance: Vec3::splat(3.0) });
    s
}

/// [`many_boxes`] of 400 spheres lit by one point light inside its bounds instead, in a gap
/// about 2 finest cells from the nearest density (8 with `far`); the centre of the bounds gets
/// about the directional light's irradiance. A light inside a cloud must see the whole cloud
/// through texels that resolve its spheres, not only the spheres next to it.
#[must_use]
pub fn cloud_lit_from_inside(far: bool, width: u32, height: u32) -> Scene {
    let mut s = many_boxes(400, width, height);
    let b = s.bounds();
    // Points in the cloud's gaps, about 2 and 8 finest cells from the nearest density.
    let at = if far { Vec3::new(0.307_057, 0.695_354, 0.518_374) } else { Vec3::new(0.305_211, 0.587_581, 0.507_361) };
    let p = b.min + (b.max - b.min) * at;
    let r2 = (p - 0.5 * (b.min + b.max)).length_squared().max(0.25);
    s.lights = vec![Light::Point { position: p, intensity: Vec3::splat(3.0 * r2) }];
    s
}

fn phase_material(name: &str, gamma: f32, albedo: Vec3, phase: Phase) -> Material {
    Material {
        name: name.into(),
        gamma,
        kind: MaterialKind::Phase { albedo, phase },
        emission: Vec3::ZERO,
        attenuation: None,
    }
}

fn volume(name: &str, grid: usize, material: usize, transform: Transform) -> Volume {
    Volume { name: name.into(), grid, material, transform, density_scale: 1.0 }
}

fn perspective(position: Vec3, target: Vec3, fov_y_deg: f32) -> Camera {
    Camera { position, target, up: Vec3::Y, projection: Projection::Perspective { fov_y_deg } }
}

fn empty_scene(camera: Camera, width: u32, height: u32) -> Scene {
    Scene {
        grids: Vec::<Arc<Grid>>::new(),
        materials: Vec::new(),
        volumes: Vec::new(),
        lights: Vec::new(),
        ambient: Vec3::ZERO,
        background: Vec3::ZERO,
        camera,
        film: Film { width, height, exposure: 0.0, view: crate::ViewTransform::Standard },
    }
}

/// SplitMix64 (Steele, Lea & Flood 2014): a tiny fixed-seed generator so scenes are
/// identical on every platform (and the unit tests' random points).
pub(crate) struct SplitMix64(pub(crate) u64);

impl SplitMix64 {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)`.
    pub(crate) fn unit(&mut self) -> f32 {
        (self.next() >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Uniform in `[−1, 1)`.
    pub(crate) fn symmetric(&mut self) -> f32 {
        2.0 * self.unit() - 1.0
    }
}

/// `grid` in a rotated box of edge 1.1 at the origin: an HG (g = 0.4) medium of γ = 6, one
/// oblique light and a perspective camera framing it at `size²` pixels. With
/// [`procedural::asymmetric_field`] at several resolutions it is the splat method's
/// convergence scene; with coarser mip levels of one grid, the level-of-detail scene.
#[must_use]
pub fn field_in_rotated_box(grid: Grid, size: u32) -> Scene {
    let mut s = homogeneous_cube(size, size);
    s.camera = Camera {
        position: Vec3::new(0.6, 0.5, 2.6),
        target: Vec3::ZERO,
        up: Vec3::Y,
        projection: Projection::Perspective { fov_y_deg: 30.0 },
    };
    s.grids = vec![Arc::new(grid)];
    s.materials = vec![Material {
        name: "field".into(),
        gamma: 6.0,
        kind: MaterialKind::Phase { albedo: Vec3::splat(0.9), phase: Phase::HenyeyGreenstein { g: 0.4 } },
        emission: Vec3::ZERO,
        attenuation: None,
    }];
    s.volumes[0].transform = Transform::centred(Vec3::ZERO, Vec3::splat(1.1), Quat::from_rotation_y(0.5));
    s.lights = vec![Light::Directional {
        direction: Vec3::new(0.5, -0.8, -0.3).normalize(),
        irradiance: Vec3::new(3.0, 2.8, 2.5),
    }];
    s
}
