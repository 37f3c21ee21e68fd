//! Bundle bytes: any byte string given to the bundle reader is either a bundle that keeps every
//! promise of docs/bundle.md or a clear error, never a panic, a hang or an out-of-memory.
//! Seeds: the fixture with its ONNX graphs cut to a few bytes (the reader does not parse ONNX;
//! `manifest` and `sequence` cover the graphs), so mutations land in the header and tensors.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rsmt::bundle::Bundle;

fuzz_target!(|data: &[u8]| {
    if let Ok(b) = Bundle::from_bytes(data) {
        let m = b.manifest();
        assert_eq!(m.pose_floats(), 10 + 4 * m.joint_count());
        for name in &m.starts {
            let (frames, poses) = b.start_clip(name).expect("a listed start has its clip");
            assert!(frames >= 10, "start {name}: {frames} frames");
            assert_eq!(poses.len(), frames * m.pose_floats());
        }
        for name in &m.styles {
            assert!(
                b.style_tensors(name).is_some(),
                "style {name} has no tensors"
            );
        }
    }
});
