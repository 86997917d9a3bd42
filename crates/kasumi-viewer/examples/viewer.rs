//! Runs the viewer (or `--bench`) without the `kasumi` binary:
//! `cargo run --release -p kasumi-viewer --example viewer -- [SCENE] [--bench]`.

fn main() {
    let mut opts = kasumi_viewer::ViewerOptions::default();
    for arg in std::env::args().skip(1) {
        match arg.as_str() {
            "--bench" => opts.bench = true,
            _ => opts.scene = Some(arg.into()),
        }
    }
    if let Err(e) = kasumi_viewer::run(opts) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
