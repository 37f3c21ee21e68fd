//! Style clips through the C API: any shape (frames, floats per pose, struct size), frame rate,
//! convention and pose values, including NaN, infinities, huge and negative numbers. The call
//! returns a documented status; a style it accepts is usable (a character steps with it and its
//! poses stay finite), and a failed `rsmt_set_style_clip` leaves the character's motion as if it
//! never happened.
#![no_main]

use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use rsmt::ffi::RsmtStatus as S;
use rsmt::ffi::character::*;
use rsmt::ffi::model::*;
use rsmt::ffi::style::*;
use rsmt_fuzz::{Reader, TINY};

struct Fixture {
    model: u64,
    pose_floats: usize,
    clip: Vec<f32>,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let mut model = 0;
        assert_eq!(
            unsafe { rsmt_load_model_from_memory(TINY.as_ptr(), TINY.len(), &mut model) },
            S::Ok
        );
        let m = get_model(model).unwrap();
        let (_, poses) = m.bundle().start_clip("walk").unwrap();
        Fixture {
            model,
            pose_floats: m.manifest().pose_floats(),
            clip: poses.to_vec(),
        }
    })
}

fn character(f: &Fixture) -> u64 {
    let mut d = RsmtCharacterDesc::default();
    unsafe { rsmt_character_desc_default(&mut d) };
    d.noise_scale = 0.0;
    let mut c = 0;
    assert_eq!(unsafe { rsmt_create_character(f.model, &d, &mut c) }, S::Ok);
    c
}

fn step(c: u64, n: usize) -> Vec<f32> {
    let mut out = vec![0.0; n];
    assert_eq!(
        unsafe { rsmt_step(c, out.as_mut_ptr(), n, std::ptr::null_mut()) },
        S::Ok
    );
    out
}

fuzz_target!(|data: &[u8]| {
    let f = fixture();
    let n = f.pose_floats;
    let mut r = Reader::new(data);
    // Shape: usually the model's pose size and a frame count near the accepted range.
    let pose_floats = match r.u8() % 4 {
        0 => r.u32(),
        1 => (n as u32).wrapping_add(r.u8() as u32).wrapping_sub(128),
        _ => n as u32,
    };
    let frames = match r.u8() % 4 {
        0 => r.u32(),
        _ => r.u8() as u32,
    };
    let fps = r.f32();
    let convention = r.u8() as u32 % 6;
    let struct_size = if r.u8() == 0xff {
        r.u32()
    } else {
        std::mem::size_of::<RsmtClipView>() as u32
    };
    // Poses: the walk clip tiled, with fuzzed values written over it; the buffer always holds
    // what the view claims (up to a bound: beyond it the view claims more than the buffer, which
    // the C contract forbids, so such views are skipped).
    let want = (frames as usize).saturating_mul(pose_floats as usize);
    if want > 1 << 20 {
        return;
    }
    let mut poses: Vec<f32> = f.clip.iter().copied().cycle().take(want).collect();
    while !r.is_empty() && !poses.is_empty() {
        let at = r.u32() as usize % poses.len();
        poses[at] = r.f32();
    }
    let view = RsmtClipView {
        struct_size,
        frames,
        pose_floats,
        fps,
        poses: if want == 0 {
            std::ptr::null()
        } else {
            poses.as_ptr()
        },
        convention,
    };
    let mut style = 0;
    let s = unsafe { rsmt_create_style(f.model, &view, &mut style) };
    let a = character(f);
    let twin = character(f);
    let r2 = unsafe { rsmt_set_style_clip(a, &view) };
    assert_eq!(s, r2, "create_style and set_style_clip disagree");
    if s == S::Ok {
        assert_eq!(rsmt_set_style(twin, style), S::Ok);
        assert_eq!(rsmt_destroy_style(style), S::Ok);
    } else {
        assert!(
            matches!(
                s,
                S::NullArgument | S::WrongSize | S::InvalidArgument | S::NotFinite | S::Inference
            ),
            "unexpected status {s:?}"
        );
        assert_eq!(style, 0, "out written on error");
    }
    // Both characters go through the same transition and must move identically.
    let mut target = step(a, n);
    step(twin, n);
    target[2] += 1.0;
    let mut td = RsmtTargetDesc::default();
    unsafe { rsmt_target_desc_default(&mut td) };
    td.pose_floats = n as u32;
    td.target = target.as_ptr();
    td.seconds = 0.3;
    for c in [a, twin] {
        assert_eq!(unsafe { rsmt_set_target(c, &td) }, S::Ok);
    }
    for _ in 0..3 {
        let pa = step(a, n);
        let pb = step(twin, n);
        assert!(pa.iter().all(|v| v.is_finite()), "non-finite pose");
        assert_eq!(pa, pb);
    }
    for c in [a, twin] {
        assert_eq!(rsmt_destroy_character(c), S::Ok);
    }
});
