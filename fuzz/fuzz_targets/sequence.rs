//! A sequence of C-API calls decoded from the input, through the real `extern "C"` functions:
//! create, destroy and destroy_all, targets, styles, phase, pushed frames, step, advance,
//! batch, save and restore, with live, destroyed, null, foreign and wrong-kind handles and
//! broken sizes and pointers. Every call must return a documented status (never a panic), a
//! successful step must give finite poses, and a failed call must not change the character (its
//! saved state is the same before and after).
#![no_main]

use std::ffi::c_void;
use std::ptr::{null, null_mut};

use libfuzzer_sys::fuzz_target;
use rsmt::ffi::RsmtStatus as S;
use rsmt::ffi::character::*;
use rsmt::ffi::handles::{HandleKind, pack, unpack};
use rsmt::ffi::model::*;
use rsmt::ffi::style::*;
use rsmt::ffi::{RsmtModel, rsmt_destroy_all};
use rsmt_fuzz::{Reader, TINY};

struct World {
    model: RsmtModel,
    n: usize,
    np: usize,
    /// Every handle seen (live or not), and a few that never were.
    handles: Vec<u64>,
    chars: Vec<u64>,
    blobs: Vec<Vec<u8>>,
    /// The walk clip: a base for poses.
    walk: Vec<f32>,
}

fn load() -> RsmtModel {
    let mut m = 0;
    assert_eq!(
        unsafe { rsmt_load_model_from_memory(TINY.as_ptr(), TINY.len(), &mut m) },
        S::Ok
    );
    m
}

impl World {
    fn new() -> World {
        let model = load();
        let mut info = RsmtModelInfo {
            struct_size: std::mem::size_of::<RsmtModelInfo>() as u32,
            ..Default::default()
        };
        assert_eq!(unsafe { rsmt_get_model_info(model, &mut info) }, S::Ok);
        let m = get_model(model).unwrap();
        let (_, walk) = m.bundle().start_clip("walk").unwrap();
        World {
            model,
            n: info.pose_floats as usize,
            np: 2 * info.phase_channels as usize,
            handles: vec![0, u64::MAX, model],
            chars: Vec::new(),
            blobs: Vec::new(),
            walk: walk.to_vec(),
        }
    }

    /// A handle: mostly a character of this run, else anything seen, a kind-swapped one or a
    /// random value.
    fn handle(&self, r: &mut Reader) -> u64 {
        let k = r.u8();
        match k % 8 {
            0..=3 if !self.chars.is_empty() => self.chars[r.u8() as usize % self.chars.len()],
            4 | 5 => self.handles[r.u8() as usize % self.handles.len()],
            6 => {
                let h = self.handles[r.u8() as usize % self.handles.len()];
                let (_, g, s) = unpack(h);
                let kind = [HandleKind::Model, HandleKind::Style, HandleKind::Character]
                    [r.u8() as usize % 3];
                pack(kind, g, s)
            }
            _ => r.u64(),
        }
    }

    fn pose_len(&self, r: &mut Reader) -> usize {
        match r.u8() % 8 {
            0 => 0,
            1 => self.n - 1,
            2 => self.n + 1,
            3 => r.u16() as usize,
            _ => self.n,
        }
    }

    /// A pose near the walk clip, some values fuzzed.
    fn pose(&self, r: &mut Reader, len: usize) -> Vec<f32> {
        let f = r.u8() as usize % (self.walk.len() / self.n);
        let mut p: Vec<f32> = self.walk[f * self.n..(f + 1) * self.n]
            .iter()
            .copied()
            .cycle()
            .take(len)
            .collect();
        p.resize(len, 0.0);
        for _ in 0..r.u8() % 4 {
            if !p.is_empty() {
                let at = r.u16() as usize % p.len();
                p[at] = r.f32();
            }
        }
        if r.bool() && len >= 3 {
            p[2] += r.u8() as f32 / 32.0; // a target ahead
        }
        p
    }

    fn saved(&self, c: u64) -> Option<Vec<u8>> {
        let mut need = 0usize;
        let s = unsafe { rsmt_save_state(c, null_mut(), 0, &mut need) };
        if s != S::BufferTooSmall {
            return None;
        }
        let mut b = vec![0u8; need];
        let s = unsafe { rsmt_save_state(c, b.as_mut_ptr() as *mut c_void, b.len(), &mut need) };
        (s == S::Ok).then_some(b)
    }
}

fn documented(s: S) {
    assert!(
        !matches!(s, S::Panic | S::Poisoned),
        "a call returned {s:?}: {}",
        rsmt::ffi::status::last_error()
    );
}

/// An output buffer of `len` floats, or NULL, or one float in (misaligned).
enum Out {
    Buf(Vec<f32>),
    Null,
    Misaligned(Vec<f32>),
}

impl Out {
    fn new(r: &mut Reader, len: usize) -> Out {
        match r.u8() % 16 {
            0 => Out::Null,
            1 => Out::Misaligned(vec![0.0; len + 1]),
            _ => Out::Buf(vec![0.0; len]),
        }
    }
    fn ptr(&mut self) -> *mut f32 {
        match self {
            Out::Buf(v) => v.as_mut_ptr(),
            Out::Null => null_mut(),
            Out::Misaligned(v) => unsafe { (v.as_mut_ptr() as *mut u8).add(1) as *mut f32 },
        }
    }
}

fn run(w: &mut World, r: &mut Reader) {
    let mut ops = 0;
    while !r.is_empty() && ops < 64 {
        ops += 1;
        let op = r.u8() % 18;
        let op = if op == 15 && r.u8() % 16 != 0 { 16 } else { op };
        // A live character's state before a call that may fail: a failure must not change it.
        let c = w.handle(r);
        let before = if op != 0 && op != 15 {
            w.saved(c)
        } else {
            None
        };
        let s = match op {
            0 => {
                let mut d = RsmtCharacterDesc::default();
                unsafe { rsmt_character_desc_default(&mut d) };
                d.convention = r.u8() as u32 % 5;
                d.seed = r.u8() as u64;
                d.noise_scale = if r.bool() { r.f32() } else { 1.0 };
                if r.bool() {
                    d.style = w.handle(r);
                }
                let hist;
                match r.u8() % 4 {
                    0 => d.start_name = c"walk".as_ptr(),
                    1 => d.start_name = c"nope".as_ptr(),
                    2 => {
                        // The buffer always holds what the desc claims (frames × its pose size).
                        let frames = r.u8() as usize % 16;
                        let pf = if r.bool() { w.n } else { r.u8() as usize };
                        let mut h = Vec::new();
                        for _ in 0..frames {
                            h.extend(w.pose(r, pf));
                        }
                        hist = h;
                        d.history = if frames == 0 { null() } else { hist.as_ptr() };
                        d.history_frames = frames as u32;
                        d.pose_floats = pf as u32;
                    }
                    _ => {}
                }
                let model = if r.u8() % 8 == 0 {
                    w.handle(r)
                } else {
                    w.model
                };
                let mut out = 0;
                let s = unsafe { rsmt_create_character(model, &d, &mut out) };
                if s == S::Ok {
                    w.chars.push(out);
                    w.handles.push(out);
                } else {
                    assert_eq!(out, 0, "out written on error");
                }
                s
            }
            1 => rsmt_destroy_character(c),
            2 => {
                let len = w.pose_len(r);
                let target = w.pose(r, len);
                let prev = w.pose(r, len);
                let mut d = RsmtTargetDesc::default();
                unsafe { rsmt_target_desc_default(&mut d) };
                d.pose_floats = len as u32;
                d.target = if len == 0 { null() } else { target.as_ptr() };
                d.seconds = match r.u8() % 4 {
                    0 => r.f32(),
                    _ => r.u8() as f32 / 64.0,
                };
                d.flags = r.u8() as u32 % 3;
                if r.u8() % 4 == 0 && len > 0 {
                    d.target_prev = prev.as_ptr();
                }
                d.root_velocity = [r.f32(), r.f32(), r.f32()];
                unsafe { rsmt_set_target(c, &d) }
            }
            3 => rsmt_set_style(c, w.handle(r)),
            4 => {
                let mut st = 0;
                let name = if r.bool() { c"neutral" } else { c"happy" };
                let s = unsafe { rsmt_get_builtin_style(w.model, name.as_ptr(), &mut st) };
                if s == S::Ok {
                    w.handles.push(st);
                }
                s
            }
            5 => rsmt_destroy_style(w.handle(r)),
            6 | 7 | 8 => {
                let len = w.pose_len(r);
                let mut out = Out::new(r, len);
                let mut flags = 0u32;
                let s = unsafe { rsmt_step(c, out.ptr(), len, &mut flags) };
                if s == S::Ok
                    && let Out::Buf(v) = &out
                {
                    assert!(v.iter().all(|x| x.is_finite()), "non-finite pose out");
                }
                s
            }
            9 => {
                let len = w.pose_len(r);
                let mut out = Out::new(r, len);
                let dt = if r.bool() {
                    r.f32()
                } else {
                    r.u8() as f32 / 100.0
                };
                let s = unsafe { rsmt_advance(c, dt, out.ptr(), len, null_mut()) };
                if s == S::Ok
                    && let Out::Buf(v) = &out
                {
                    assert!(v.iter().all(|x| x.is_finite()), "non-finite pose out");
                }
                s
            }
            10 => {
                let count = r.u8() as usize % 6;
                let hs: Vec<u64> = (0..count).map(|_| w.handle(r)).collect();
                let n_each = if r.u8() % 8 == 0 {
                    r.u8() as usize
                } else {
                    w.n
                };
                let mut out = vec![0.0f32; count * n_each];
                let mut flags = vec![0u32; count];
                let mut st = vec![S::Ok; count];
                let s = unsafe {
                    rsmt_step_batch(
                        hs.as_ptr(),
                        count,
                        out.as_mut_ptr(),
                        n_each,
                        flags.as_mut_ptr(),
                        st.as_mut_ptr(),
                    )
                };
                for (i, &e) in st.iter().enumerate() {
                    documented(e);
                    if e == S::Ok && (s == S::Ok || s == S::Partial) {
                        let p = &out[i * n_each..i * n_each + w.n.min(n_each)];
                        assert!(p.iter().all(|x| x.is_finite()), "non-finite batch pose");
                    }
                }
                s
            }
            11 => match w.saved(c) {
                Some(b) => {
                    w.blobs.push(b);
                    S::Ok
                }
                None => unsafe { rsmt_save_state(c, null_mut(), 0, null_mut()) },
            },
            12 => {
                let mut b = if w.blobs.is_empty() {
                    r.rest().to_vec()
                } else {
                    w.blobs[r.u8() as usize % w.blobs.len()].clone()
                };
                // Damage it now and then: a flipped byte, a cut.
                match r.u8() % 4 {
                    0 if !b.is_empty() => {
                        let at = r.u16() as usize % b.len();
                        b[at] ^= r.u8() | 1;
                    }
                    1 => b.truncate(r.u16() as usize),
                    _ => {}
                }
                unsafe { rsmt_restore_state(c, b.as_ptr() as *const c_void, b.len()) }
            }
            13 => {
                let len = w.pose_len(r);
                let p = w.pose(r, len);
                unsafe { rsmt_push_frame(c, if len == 0 { null() } else { p.as_ptr() }, len) }
            }
            14 => {
                let len = if r.bool() { w.np } else { r.u8() as usize % 32 };
                let ph: Vec<f32> = (0..len).map(|_| r.f32()).collect();
                unsafe { rsmt_set_phase(c, ph.as_ptr(), len) }
            }
            15 => {
                // destroy_all (rarely: a fresh model costs a load): every handle goes stale.
                let s = rsmt_destroy_all();
                w.chars.clear();
                w.model = load();
                w.handles.push(w.model);
                s
            }
            16 => {
                let mut dp = [0.0f32; 3];
                let mut dr = [0.0f32; 4];
                let s = unsafe { rsmt_get_root_motion(c, dp.as_mut_ptr(), dr.as_mut_ptr()) };
                if s == S::Ok {
                    assert!(dp.iter().chain(&dr).all(|x| x.is_finite()));
                }
                let mut fl = 0;
                documented(unsafe { rsmt_get_frames_left(c, &mut fl) });
                s
            }
            _ => {
                let mut st = RsmtClipView::default();
                let frames = r.u8() as usize % 40;
                let len = frames * w.n;
                let poses: Vec<f32> = w.walk.iter().copied().cycle().take(len).collect();
                st.frames = frames as u32;
                st.pose_floats = w.n as u32;
                st.fps = if r.bool() { 30.0 } else { r.f32() };
                st.poses = if len == 0 { null() } else { poses.as_ptr() };
                unsafe { rsmt_set_style_clip(c, &st) }
            }
        };
        documented(s);
        if s != S::Ok
            && s != S::Partial
            && let Some(b) = before
        {
            // Destroyed handles and failed calls: a character that still exists is unchanged.
            if let Some(after) = w.saved(c) {
                assert!(
                    after == b,
                    "op {op} failed with {s:?} but changed the character"
                );
            }
        }
    }
}

fuzz_target!(|data: &[u8]| {
    thread_local! {
        static WORLD: std::cell::RefCell<Option<World>> = const { std::cell::RefCell::new(None) };
    }
    WORLD.with(|cell| {
        let mut slot = cell.borrow_mut();
        let w = slot.get_or_insert_with(World::new);
        let mut r = Reader::new(data);
        run(w, &mut r);
        // Each input starts from the same world: this run's characters and styles go.
        for c in w.chars.drain(..) {
            let _ = rsmt_destroy_character(c);
        }
        for h in std::mem::take(&mut w.handles) {
            if unpack(h).0 == HandleKind::Style as u8 {
                let _ = rsmt_destroy_style(h);
            }
        }
        w.handles = vec![0, u64::MAX, w.model];
        w.blobs.clear();
    });
});
