//! Manifests: the fixture's tensors under a mutated manifest. A manifest the reader accepts must
//! also build, dry-run and animate (a character steps through a short transition with finite
//! poses), or fail with an error; nothing may panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rsmt::bundle::Bundle;
use rsmt::character::{Character, Start};
use rsmt::model::Model;
use rsmt_fuzz::tiny_with_manifest;
use std::sync::Arc;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(bundle) = Bundle::from_bytes(&tiny_with_manifest(text)) else {
        return;
    };
    let Ok(model) = Model::from_bundle(bundle) else {
        return;
    };
    let model = Arc::new(model);
    let start = model.bundle().starts().next().map(|(n, _)| n.to_string());
    let Some(start) = start else { return };
    let Ok(mut ch) = Character::new(model.clone(), Start::Builtin(&start), 1) else {
        return;
    };
    let mut pose = ch.current_pose().to_vec();
    let mut target = pose.clone();
    target[2] += 1.0;
    if ch.set_target(&target, None, None, 0.5).is_err() {
        return;
    }
    for _ in 0..4 {
        if ch.step(&mut pose).is_err() {
            return;
        }
        assert!(pose.iter().all(|v| v.is_finite()), "non-finite pose");
    }
});
