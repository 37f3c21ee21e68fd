//! BVH text: the reader gives a take whose arrays agree with its hierarchy and frame count, or
//! an error; a take it accepts runs forward kinematics and writes back out without panicking,
//! and what it writes reads back with the same hierarchy and frame count.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rsmt::bvh::Bvh;
use rsmt::geometry::EulerOrder;

fuzz_target!(|data: &[u8]| {
    let Ok(b) = Bvh::from_bytes(data) else { return };
    let j = b.num_joints();
    assert_eq!(b.parents.len(), j);
    assert_eq!(b.offsets.len(), j);
    assert_eq!(b.channels.len(), j);
    assert_eq!(b.rotations.len(), b.num_frames * j);
    assert_eq!(b.positions.len(), b.num_frames * j);
    for (k, &p) in b.parents.iter().enumerate() {
        assert!(p < k as i32, "joint {k} has parent {p}");
    }
    let mut gpos = vec![Default::default(); j];
    let mut grot = vec![Default::default(); j];
    for f in 0..b.num_frames.min(4) {
        b.fk(f, &mut gpos, &mut grot);
    }
    if let Ok(text) = b.to_text(EulerOrder::ZYX) {
        let back = Bvh::parse(&text).expect("a written BVH reads back");
        assert_eq!(back.names, b.names);
        assert_eq!(back.parents, b.parents);
        assert_eq!(back.num_frames, b.num_frames);
    }
});
