//! A kasumi cloud inside a bevy app, drawn on bevy's own device through its render schedule.
//!
//! - The cloud is a kasumi scene file (`assets/small-cloud.ron`, 1,000 particles) run through
//!   `kasumi_core::stages::Stages`, the stage sequence the CLI and the viewer call, in bevy's
//!   render world. Each frame the camera comes from bevy's extracted view and the sun from a
//!   bevy `DirectionalLight`: a camera move re-runs the view pass only, a sun move the light
//!   pass and the view pass, a still frame neither, and the splat stream is uploaded only when
//!   the view pass re-ran (`SplatRenderer::prepare`); otherwise only bevy's depth texture of
//!   the frame is bound again (`SplatRenderer::set_engine_depth`).
//! - The splats are drawn by `kasumi_gpu::SplatRenderer` into bevy's HDR main texture, in the
//!   `Core3d` schedule after the transparent pass and before tone mapping, reading bevy's
//!   depth buffer (reversed infinite Z), which ends every pixel's volume at the opaque surface
//!   there: the tower cutting through the cloud hides what lies behind it and shows what lies
//!   in front.
//! - bevy 0.20 uses glam 0.33 and kasumi glam 0.34: vectors and matrices cross as arrays.
//!
//! ```text
//! cargo run --release                      # a window; the camera orbits and the sun turns
//! cargo run --release -- --headless out.png
//! ```
//!
//! `--headless` renders into an image without a window or display, runs a fixed script (the
//! camera moves, then the sun, then nothing), prints which stages each frame ran and writes
//! the last frame. `check.sh` builds and runs it.

use std::path::{Path, PathBuf};
use std::time::Duration;

use bevy::app::ScheduleRunnerPlugin;
use bevy::camera::RenderTarget;
use bevy::core_pipeline::core_3d::main_transparent_pass_3d;
use bevy::core_pipeline::{Core3d, Core3dSystems};
use bevy::prelude::*;
use bevy::render::extract_component::{ExtractComponent, ExtractComponentPlugin};
use bevy::render::render_resource::{TextureFormat, TextureUsages};
use bevy::render::renderer::{RenderContext, RenderDevice, RenderQueue, ViewQuery};
use bevy::render::view::screenshot::{Screenshot, ScreenshotCaptured, save_to_disk};
use bevy::render::view::{ExtractedView, ViewDepthStencilTexture, ViewTarget};
use bevy::render::{Extract, ExtractSchedule, Render, RenderApp, RenderPlugin, RenderSystems};
use bevy::window::ExitCondition;
use bevy::winit::WinitPlugin;
use kasumi_gpu::kasumi_core::pipeline::SplatSettings;
use kasumi_gpu::kasumi_core::scene::{Camera as KasumiCamera, Light, Projection as KasumiProjection, Scene};
use kasumi_gpu::kasumi_core::stages::Stages;
use kasumi_gpu::{EngineDepth, SplatRenderer, TargetDesc, glam as kglam};

/// The headless film.
const HEADLESS_SIZE: (u32, u32) = (640, 360);

/// Marks the camera whose view draws the cloud (extracted to the render world).
#[derive(Component, Clone, ExtractComponent)]
#[extract_app(RenderApp)]
struct KasumiView;

/// Marks the directional light that lights the cloud.
#[derive(Component)]
struct Sun;

/// The scene file and what the app does with it.
#[derive(Resource, Clone)]
struct Options {
    scene: PathBuf,
    headless: Option<PathBuf>,
    /// Draws the bevy scene alone (what `check.sh` compares against).
    no_cloud: bool,
    /// An image of the same film to count the pixels that differ from.
    compare_with: Option<PathBuf>,
}

fn main() -> AppExit {
    let mut args = std::env::args().skip(1);
    let mut options = Options {
        scene: Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/small-cloud.ron"),
        headless: None,
        no_cloud: false,
        compare_with: None,
    };
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--headless" => options.headless = Some(args.next().unwrap_or_else(|| "kasumi-bevy.png".into()).into()),
            "--scene" => options.scene = args.next().map(PathBuf::from).unwrap_or(options.scene),
            "--no-cloud" => options.no_cloud = true,
            "--compare-with" => options.compare_with = args.next().map(PathBuf::from),
            other => {
                eprintln!(
                    "unknown argument {other:?}; usage: kasumi-bevy [--scene FILE.ron] [--headless OUT.png [--no-cloud] [--compare-with PNG]]"
                );
                return AppExit::error();
            }
        }
    }
    let scene = match kasumi_scenes::file::load(&options.scene) {
        Ok(scene) => scene,
        Err(e) => {
            eprintln!("{e}");
            return AppExit::error();
        }
    };

    let mut app = App::new();
    // Pipelines compile before their first frame, so the headless script's frames show every mesh.
    let render = RenderPlugin { synchronous_pipeline_compilation: options.headless.is_some(), ..default() };
    if options.headless.is_some() {
        app.add_plugins((
            DefaultPlugins
                .set(render)
                .set(WindowPlugin { primary_window: None, exit_condition: ExitCondition::DontExit, ..default() })
                .disable::<WinitPlugin>(),
            ScheduleRunnerPlugin::run_loop(Duration::ZERO),
        ));
    } else {
        app.add_plugins(DefaultPlugins.set(render));
    }
    let background = scene.background;
    app.insert_resource(ClearColor(Color::linear_rgb(background.x, background.y, background.z)))
        .insert_resource(options.clone())
        .add_plugins(KasumiPlugin { scene, draw: !options.no_cloud })
        .add_systems(Startup, setup);
    if options.headless.is_some() {
        app.add_systems(Update, script);
    } else {
        app.add_systems(Update, animate);
    }
    app.run()
}

/// The bevy half of the app: the ground, a tower through the cloud, the sun and the camera.
fn setup(
    mut commands: Commands,
    mut meshes: ResMut<Assets<Mesh>>,
    mut materials: ResMut<Assets<StandardMaterial>>,
    mut images: ResMut<Assets<Image>>,
    options: Res<Options>,
    cloud: Res<CloudBounds>,
) {
    let (centre, radius) = (cloud.centre, cloud.radius);
    commands.spawn((
        Mesh3d(meshes.add(Plane3d::default().mesh().size(8.0 * radius, 8.0 * radius))),
        MeshMaterial3d(materials.add(Color::srgb(0.35, 0.42, 0.3))),
        Transform::from_xyz(centre.x, 0.0, centre.z),
    ));
    // Through the cloud, right of its centre: the cloud's front hides part of it, and it hides the back.
    let tower = 0.18 * radius;
    commands.spawn((
        Mesh3d(meshes.add(Cuboid::new(tower, 2.0 * (centre.y + radius), tower))),
        MeshMaterial3d(materials.add(Color::srgb(0.6, 0.55, 0.5))),
        Transform::from_xyz(centre.x + 0.3 * radius, 0.0, centre.z),
    ));
    commands.spawn((
        Sun,
        DirectionalLight { illuminance: 10_000.0, shadow_maps_enabled: true, ..default() },
        Transform::default().looking_to(Vec3::new(0.75, -0.45, 0.5), Vec3::Y),
    ));

    let eye = centre + Vec3::new(0.2 * radius, -0.15 * radius, 2.6 * radius);
    let mut camera = commands.spawn((
        KasumiView,
        Camera3d {
            // kasumi reads bevy's depth buffer as a texture.
            depth_texture_usages: (TextureUsages::RENDER_ATTACHMENT | TextureUsages::TEXTURE_BINDING).into(),
            ..default()
        },
        // Linear radiance in, bevy's tone mapping out; one sample a pixel, as kasumi draws.
        bevy::camera::Hdr,
        Msaa::Off,
        Projection::Perspective(PerspectiveProjection { fov: 40f32.to_radians(), ..default() }),
        Transform::from_translation(eye).looking_at(centre, Vec3::Y),
    ));
    if options.headless.is_some() {
        let (w, h) = HEADLESS_SIZE;
        let image = images.add(Image::new_target_texture(w, h, TextureFormat::Rgba8UnormSrgb, None));
        camera.insert(RenderTarget::Image(image.clone().into()));
        commands.insert_resource(Film(image));
    }
}

/// The image the headless camera renders into.
#[derive(Resource)]
struct Film(Handle<Image>);

/// The window: the camera orbits the cloud and the sun turns about the vertical.
fn animate(
    time: Res<Time>,
    cloud: Res<CloudBounds>,
    mut camera: Query<&mut Transform, (With<KasumiView>, Without<Sun>)>,
    mut sun: Query<&mut Transform, With<Sun>>,
) {
    let t = time.elapsed_secs();
    let (centre, radius) = (cloud.centre, cloud.radius);
    for mut transform in &mut camera {
        let a = 0.15 * t;
        let eye = centre + Vec3::new(2.6 * radius * a.sin(), -0.15 * radius, 2.6 * radius * a.cos());
        *transform = Transform::from_translation(eye).looking_at(centre, Vec3::Y);
    }
    for mut transform in &mut sun {
        let a = 0.4 * t;
        *transform = Transform::default().looking_to(Vec3::new(0.9 * a.cos(), -0.45, 0.9 * a.sin()), Vec3::Y);
    }
}

/// The headless script, one step a frame after two to settle: the camera moves, the sun turns,
/// nothing changes, and that last frame is written.
fn script(
    mut frame: Local<u32>,
    mut commands: Commands,
    options: Res<Options>,
    film: Res<Film>,
    cloud: Res<CloudBounds>,
    mut camera: Query<&mut Transform, (With<KasumiView>, Without<Sun>)>,
    mut sun: Query<&mut Transform, With<Sun>>,
) {
    *frame += 1;
    let (centre, radius) = (cloud.centre, cloud.radius);
    match *frame {
        3 => {
            for mut transform in &mut camera {
                let eye = centre + Vec3::new(-0.6 * radius, -0.1 * radius, 2.5 * radius);
                *transform = Transform::from_translation(eye).looking_at(centre, Vec3::Y);
            }
        }
        5 => {
            for mut transform in &mut sun {
                *transform = Transform::default().looking_to(Vec3::new(-0.6, -0.5, 0.6), Vec3::Y);
            }
        }
        8 => {
            let Some(out) = options.headless.clone() else { return };
            let compare = options.compare_with.clone();
            commands.spawn(Screenshot::image(film.0.clone())).observe(save_to_disk(out)).observe(
                move |shot: On<ScreenshotCaptured>, mut exit: MessageWriter<AppExit>| {
                    if let Some(path) = &compare {
                        report_difference(&shot.image, path);
                    }
                    exit.write(AppExit::Success);
                },
            );
        }
        _ => {}
    }
}

/// Prints the share of the middle third of the film (where the cloud is) that differs from the
/// image at `path` by more than 8 of 255 in some channel.
fn report_difference(shot: &Image, path: &Path) {
    let other = match image::open(path) {
        Ok(other) => other.to_rgba8(),
        Err(e) => {
            error!("kasumi: {}: {e}", path.display());
            return;
        }
    };
    let shot = match shot.clone().try_into_dynamic() {
        Ok(shot) => shot.to_rgba8(),
        Err(e) => {
            error!("kasumi: the screenshot: {e}");
            return;
        }
    };
    if shot.dimensions() != other.dimensions() {
        error!("kasumi: {} is {:?}, the film {:?}", path.display(), other.dimensions(), shot.dimensions());
        return;
    }
    let (w, h) = shot.dimensions();
    let (mut differ, mut all) = (0u32, 0u32);
    for y in h / 3..2 * h / 3 {
        for x in w / 3..2 * w / 3 {
            let (a, b) = (shot.get_pixel(x, y).0, other.get_pixel(x, y).0);
            differ += u32::from((0..3).any(|c| a[c].abs_diff(b[c]) > 8));
            all += 1;
        }
    }
    info!(
        "kasumi: {:.1}% of the middle third differs from {}",
        100.0 * f64::from(differ) / f64::from(all.max(1)),
        path.display()
    );
}

/// Where the cloud is, in world units, for placing the bevy scene around it.
#[derive(Resource, Clone, Copy)]
struct CloudBounds {
    centre: Vec3,
    radius: f32,
}

/// Puts the cloud into bevy's render world and draws it in every `KasumiView`.
struct KasumiPlugin {
    scene: Scene,
    draw: bool,
}

impl Plugin for KasumiPlugin {
    fn build(&self, app: &mut App) {
        let bounds = self.scene.bounds();
        let (lo, hi) = (bounds.min, bounds.max);
        app.insert_resource(CloudBounds {
            centre: Vec3::from_array(((lo + hi) * 0.5).to_array()),
            radius: 0.5 * (hi - lo).max_element(),
        })
        .add_plugins(ExtractComponentPlugin::<KasumiView>::default());
        if !self.draw {
            return;
        }
        let Some(render_app) = app.get_sub_app_mut(RenderApp) else { return };
        render_app
            .insert_resource(KasumiState::new(self.scene.clone()))
            .add_systems(ExtractSchedule, extract_sun)
            .add_systems(Render, prepare_cloud.in_set(RenderSystems::PrepareBindGroups))
            .add_systems(Core3d, draw_cloud.in_set(Core3dSystems::MainPass).after(main_transparent_pass_3d));
    }
}

/// The render world's kasumi: the scene, its stages and the GPU pipeline for the view's format.
#[derive(Resource)]
struct KasumiState {
    scene: Scene,
    settings: SplatSettings,
    stages: Stages,
    renderer: Option<SplatRenderer>,
    /// The way the sunlight travels, from the bevy light.
    sun: kglam::Vec3,
    frame: u64,
}

impl KasumiState {
    fn new(scene: Scene) -> Self {
        Self {
            scene,
            settings: SplatSettings::default(),
            stages: Stages::new(),
            renderer: None,
            sun: kglam::Vec3::NEG_Y,
            frame: 0,
        }
    }
}

fn to_kasumi(v: Vec3) -> kglam::Vec3 {
    kglam::Vec3::from_array(v.to_array())
}

fn extract_sun(mut state: ResMut<KasumiState>, sun: Extract<Query<&GlobalTransform, With<Sun>>>) {
    if let Ok(transform) = sun.single() {
        state.sun = to_kasumi(*transform.forward());
    }
}

/// Runs what changed of the stages for the view's camera and the sun, and uploads the stream
/// when it changed.
fn prepare_cloud(
    mut state: ResMut<KasumiState>,
    device: Res<RenderDevice>,
    queue: Res<RenderQueue>,
    views: Query<(&ExtractedView, &ViewTarget, &ViewDepthStencilTexture), With<KasumiView>>,
) {
    let Ok((view, target, depth)) = views.single() else { return };
    let (width, height) = (view.viewport.z, view.viewport.w);
    if width == 0 || height == 0 {
        return;
    }
    let state = &mut *state;
    state.frame += 1;
    // The kasumi camera is bevy's: the same eye, axes and vertical field of view.
    let eye = view.world_from_view;
    let f = view.clip_from_view.y_axis.y;
    state.scene.camera = KasumiCamera {
        position: to_kasumi(eye.translation()),
        target: to_kasumi(eye.translation() + *eye.forward()),
        up: to_kasumi(*eye.up()),
        projection: KasumiProjection::Perspective { fov_y_deg: (2.0 * (1.0 / f).atan()).to_degrees() },
    };
    state.scene.film.width = width;
    state.scene.film.height = height;
    for light in &mut state.scene.lights {
        if let Light::Directional { direction, .. } = light {
            *direction = state.sun;
        }
    }
    let run = match state.stages.update(&state.scene, [width, height], &state.settings, false) {
        Ok(run) => run,
        Err(e) => {
            error!("kasumi: {e}");
            return;
        }
    };
    let (device, queue) = (device.wgpu_device(), &**queue);
    let format = target.main_texture_format();
    if state.renderer.as_ref().is_none_or(|r| r.target().format != format) {
        let desc = TargetDesc {
            format,
            blend: kasumi_gpu::wgpu::BlendState::PREMULTIPLIED_ALPHA_BLENDING,
            engine_depth: true,
        };
        state.renderer = Some(SplatRenderer::new(device, &desc));
    }
    let clip = view.clip_from_world.unwrap_or_else(|| view.clip_from_view * eye.to_matrix().inverse());
    let depth = EngineDepth {
        view: &depth.attachment.texture.default_view,
        clip_from_world: kglam::Mat4::from_cols_array(&clip.to_cols_array()),
    };
    let (Some(renderer), Some((stream_view, stream))) = (state.renderer.as_mut(), state.stages.stream()) else {
        return;
    };
    let uploaded = run.view || renderer.prepared_splats() == 0;
    let done = if uploaded {
        renderer.prepare(device, queue, stream_view, Some(depth), stream)
    } else {
        renderer.set_engine_depth(device, queue, depth)
    };
    if let Err(e) = done {
        error!("kasumi: {e}");
        return;
    }
    let ran = |yes: bool| if yes { "ran" } else { "kept" };
    let upload = if uploaded { format!("{} splats uploaded", stream.splats.len()) } else { "stream kept".into() };
    info!("kasumi frame {}: light pass {}, view pass {}, {upload}", state.frame, ran(run.light_pass), ran(run.view));
}

/// Draws the prepared splats over bevy's opaque and transparent passes, before tone mapping.
fn draw_cloud(view: ViewQuery<&ViewTarget, With<KasumiView>>, state: Res<KasumiState>, mut ctx: RenderContext) {
    let Some(renderer) = &state.renderer else { return };
    renderer.record(ctx.command_encoder(), view.into_inner().main_texture_view());
}
