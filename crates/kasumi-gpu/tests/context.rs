//! Adapter choice: a clear error naming what was found when nothing fits, and the default
//! choice has float32 blending.

mod common;

use kasumi_gpu::{AdapterRequest, GpuContext, GpuError};

#[test]
fn unknown_adapter_name_is_a_clear_error() {
    let request = AdapterRequest { name_contains: Some("no-such-adapter-7f3a".into()) };
    match GpuContext::new(&request) {
        Err(e @ GpuError::NoAdapter { .. }) => {
            let msg = e.to_string();
            assert!(msg.contains("no-such-adapter-7f3a") && msg.contains("KASUMI_ADAPTER"), "{msg}");
        }
        Err(e) => panic!("expected NoAdapter, got {e}"),
        Ok(c) => panic!("matched {}", c.adapter_name()),
    }
}

#[test]
fn default_adapter_blends_float32() {
    let Some(ctx) = common::context() else { return };
    assert!(ctx.device.features().contains(wgpu::Features::FLOAT32_BLENDABLE));
    // The adapter's limits, not the defaults (which cap buffers at 256 MiB).
    assert_eq!(ctx.device.limits().max_buffer_size, ctx.adapter.limits().max_buffer_size);
    let name = ctx.adapter_name();
    eprintln!("adapter: {name}");
    assert!(!name.is_empty());
}
