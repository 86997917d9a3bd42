//! The measurements behind `kasumi_gpu::faster_for`, the choice between the CPU compositor and
//! a software rasteriser (lavapipe): each compositor's seconds on a set of streams (the median
//! of three composites after one warm-up), the streams' splats and bounding-rectangle pixels,
//! and the least-squares fit of the cost model `faster_for` uses, CPU `a·splats + b·pixels` and
//! GPU `c + d·splats + e·pixels`. docs/PERFORMANCE.md §"Which compositor" has the table.
//!
//! ```text
//! cargo bench --bench crossover
//! ```
//!
//! Without a wgpu adapter it prints the CPU's column and says why the GPU's is missing.

use std::path::Path;
use std::time::Instant;

use kasumi_core::Scene;
use kasumi_core::compositor::CpuCompositor;
use kasumi_core::merge::auto_merge;
use kasumi_core::pipeline::{self, SplatSettings};
use kasumi_core::splat::{Compositing, SplatStream};
use kasumi_core::{Image, scene::View};
use kasumi_gpu::{AdapterRequest, GpuContext, HeadlessRenderer};
use kasumi_scenes::generator::Generator;

/// `assets/NAME.ron` at `size`, with its cloud generator cut to `particles` when given.
fn scene(name: &str, size: [u32; 2], particles: Option<u32>) -> Scene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("assets/{name}.ron"));
    let mut file = kasumi_scenes::file::read(&path).expect("the asset reads");
    for g in &mut file.generators {
        if let (Generator::Cloud(p), Some(n)) = (g, particles) {
            p.particles = n;
        }
    }
    let mut scene = file.build(&path).expect("the asset builds");
    [scene.film.width, scene.film.height] = size;
    scene
}

/// Median seconds of three runs of `f` after one warm-up.
fn median_seconds(mut f: impl FnMut()) -> f64 {
    f();
    let mut t: Vec<f64> = (0..3)
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[1]
}

/// Pixels of the splats' bounding rectangles, summed.
fn bounded_pixels(view: &View, stream: &SplatStream) -> u64 {
    let bases: Vec<_> = stream.bases.iter().map(|b| b.in_view(view)).collect();
    stream
        .splats
        .iter()
        .filter_map(|s| bases[s.basis as usize].pixel_bounds(view, s))
        .map(|[x0, y0, x1, y1]| u64::from(x1 - x0) * u64::from(y1 - y0))
        .sum()
}

/// Least squares `x` of `rows · x ≈ y` by the normal equations (Gauss–Jordan, a few columns).
fn least_squares<const N: usize>(rows: &[[f64; N]], y: &[f64]) -> [f64; N] {
    let mut a = [[0.0; N]; N];
    let mut b = [0.0; N];
    for (r, &yi) in rows.iter().zip(y) {
        for i in 0..N {
            b[i] += r[i] * yi;
            for j in 0..N {
                a[i][j] += r[i] * r[j];
            }
        }
    }
    for col in 0..N {
        let pivot = (col..N).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs())).expect("a column");
        a.swap(col, pivot);
        b.swap(col, pivot);
        for row in 0..N {
            if row != col && a[col][col] != 0.0 {
                let f = a[row][col] / a[col][col];
                let pivot_row = a[col];
                for (x, p) in a[row].iter_mut().zip(pivot_row) {
                    *x -= f * p;
                }
                b[row] -= f * b[col];
            }
        }
    }
    std::array::from_fn(|i| if a[i][i] != 0.0 { b[i] / a[i][i] } else { 0.0 })
}

fn main() {
    let streams = [
        ("cloud, 3 particles, 160×120, unmerged", scene("cloud", [160, 120], Some(3)), false),
        ("cloud, 30 particles, 160×120, unmerged", scene("cloud", [160, 120], Some(30)), false),
        ("small-cloud 160×120", scene("small-cloud", [160, 120], None), true),
        ("cloud, 300 particles, 160×120, unmerged", scene("cloud", [160, 120], Some(300)), false),
        ("explosion 160×120", scene("explosion", [160, 120], None), true),
        ("small-cloud 640×480", scene("small-cloud", [640, 480], None), true),
        ("small-cloud 1280×960", scene("small-cloud", [1280, 960], None), true),
        ("cloud 500×424", scene("cloud", [500, 424], None), true),
    ];
    let mut gpu = GpuContext::new(&AdapterRequest::from_env()).map(HeadlessRenderer::new);
    if let Err(e) = &gpu {
        eprintln!("crossover: no GPU column: {e}");
    }
    println!("| stream | splats | bounded pixels a splat | CPU | GPU |\n|---|---|---|---|---|");
    let (mut cpu_rows, mut gpu_rows, mut cpu_s, mut gpu_s) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (name, scene, merge) in &streams {
        let merge = if *merge { auto_merge(scene, [scene.film.width, scene.film.height]) } else { None };
        let settings = SplatSettings { merge, ..SplatSettings::default() };
        let pipeline::StreamReport { view, stream, .. } = pipeline::splat_stream(scene, &settings).expect("renders");
        let (n, p) = (stream.splats.len() as f64, bounded_pixels(&view, &stream) as f64);
        let mut compositor = CpuCompositor::new(settings.tile);
        let mut image = Image::new(view.width, view.height);
        let cpu = median_seconds(|| compositor.composite(&view, &stream, Compositing::Physical, &mut image));
        cpu_rows.push([n, p]);
        cpu_s.push(cpu);
        let gpu = gpu.as_mut().ok().map(|renderer| {
            median_seconds(|| drop(renderer.render(&view, &stream, Compositing::Physical).expect("composites")))
        });
        if let Some(g) = gpu {
            gpu_rows.push([1.0, n, p]);
            gpu_s.push(g);
        }
        let gpu = gpu.map_or("–".to_owned(), |g| format!("{g:.3} s"));
        println!("| {name} | {n} | {:.0} | {cpu:.3} s | {gpu} |", p / n);
    }
    let [a, b] = least_squares(&cpu_rows, &cpu_s);
    println!("\nCPU: {:.3} µs a splat + {:.2} ns a bounded pixel", a * 1e6, b * 1e9);
    if gpu_rows.len() == cpu_rows.len() {
        let [c, d, e] = least_squares(&gpu_rows, &gpu_s);
        // A frame cannot cost less than nothing: where noise makes it negative, fit without it.
        let [c, d, e] = if c >= 0.0 {
            [c, d, e]
        } else {
            let [d, e] = least_squares(&cpu_rows, &gpu_s);
            [0.0, d, e]
        };
        println!("GPU: {c:.3} s a frame + {:.3} µs a splat + {:.2} ns a bounded pixel", d * 1e6, e * 1e9);
        println!("they cross at {:.0} bounded pixels a splat (frame cost aside)", (d - a) / (b - e));
    }
}
