//! The progressive reference render behind the method switch.
//!
//! The reference ray marcher (`kasumi_core::reference`) is far too slow for every frame, so it
//! runs on a background thread for the current view and refines in passes: a quarter-size
//! preview with one ray per pixel, then the full size with one, then with the reference's
//! default 4×4 rays. Each finished pass is handed to the UI; the full-size passes are compared
//! with the splat image of the same view (difference image and relL2). Any edit of the scene or
//! the view cancels the job through the core's [`Progress`] trait, and a new one starts.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use kasumi_core::Progress;
use kasumi_core::reference::{self, ReferenceSettings};
use kasumi_core::{Image, Scene};

/// One refinement pass: image scale (1 = full size) and rays per pixel per axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Pass {
    downscale: u32,
    spp: u32,
}

const PASSES: [Pass; 3] = [Pass { downscale: 4, spp: 1 }, Pass { downscale: 1, spp: 1 }, Pass { downscale: 1, spp: 4 }];

/// A finished pass.
#[derive(Clone, Debug)]
pub struct ReferencePass {
    /// The image, `1/downscale` of the view's size.
    pub image: Image,
    /// 1 for a full-size pass.
    pub downscale: u32,
    /// Rays per pixel per axis.
    pub spp: u32,
    /// Seconds the pass took.
    pub seconds: f64,
    /// 1-based number of this pass and the total.
    pub pass: (usize, usize),
}

#[derive(Default)]
struct Shared {
    cancel: AtomicBool,
    done: AtomicU64,
    total: AtomicU64,
    latest: Mutex<Option<Result<ReferencePass, String>>>,
}

struct Tracker<'a> {
    shared: &'a Shared,
}

impl Progress for Tracker<'_> {
    fn advance(&self, done: u64, total: u64) {
        self.shared.done.store(done, Ordering::Relaxed);
        self.shared.total.store(total, Ordering::Relaxed);
    }

    fn is_cancelled(&self) -> bool {
        self.shared.cancel.load(Ordering::Relaxed)
    }
}

/// A reference render running on its own thread.
pub struct ReferenceJob {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl ReferenceJob {
    /// Starts refining `scene` (whose film is the view's size); `wake` is called after each
    /// pass so the UI repaints.
    pub fn start(scene: Scene, wake: impl Fn() + Send + 'static) -> Self {
        let shared = Arc::new(Shared::default());
        let worker = Arc::clone(&shared);
        let thread = std::thread::spawn(move || {
            let (w, h) = (scene.film.width, scene.film.height);
            for (k, pass) in PASSES.iter().enumerate() {
                let mut s = scene.clone();
                s.film.width = (w / pass.downscale).max(1);
                s.film.height = (h / pass.downscale).max(1);
                let settings = ReferenceSettings { spp: pass.spp, ..ReferenceSettings::default() };
                let t = std::time::Instant::now();
                let result = reference::render(&s, &settings, &Tracker { shared: &worker });
                let out = match result {
                    Ok(image) => Ok(ReferencePass {
                        image,
                        downscale: pass.downscale,
                        spp: pass.spp,
                        seconds: t.elapsed().as_secs_f64(),
                        pass: (k + 1, PASSES.len()),
                    }),
                    Err(e) if e.is_cancelled() => return,
                    Err(e) => Err(e.to_string()),
                };
                let failed = out.is_err();
                if let Ok(mut latest) = worker.latest.lock() {
                    *latest = Some(out);
                }
                wake();
                if failed {
                    return;
                }
            }
        });
        Self { shared, thread: Some(thread) }
    }

    /// The newest finished pass (or the error that stopped it), once.
    pub fn take_latest(&self) -> Option<Result<ReferencePass, String>> {
        self.shared.latest.lock().ok()?.take()
    }

    /// Fraction of the current pass done, in `[0, 1]`.
    #[must_use]
    pub fn progress(&self) -> f32 {
        let total = self.shared.total.load(Ordering::Relaxed);
        if total == 0 { 0.0 } else { self.shared.done.load(Ordering::Relaxed) as f32 / total as f32 }
    }

    /// True while passes remain.
    #[must_use]
    pub fn is_running(&self) -> bool {
        self.thread.as_ref().is_some_and(|t| !t.is_finished())
    }
}

impl Drop for ReferenceJob {
    /// Cancels the render and waits for its thread (it stops within one row of pixels).
    fn drop(&mut self) {
        self.shared.cancel.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            // A panicking worker has nothing left to clean up.
            let _ = t.join();
        }
    }
}
