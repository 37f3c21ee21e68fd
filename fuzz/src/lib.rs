//! The fuzz targets' bodies (`fuzz_targets/*.rs` hand libFuzzer's input to `<target>::run`), a
//! reader that turns the fuzzer's bytes into values (running out of bytes gives zeros, so every
//! input is a valid program), and the fixture bundle. cli/tests/fuzz_seeds.rs runs the same
//! bodies over the committed seeds (fuzz/seeds) in the normal test suite.

use std::sync::OnceLock;

/// The tiny fixture bundle (random weights, every code path).
pub const TINY: &[u8] = include_bytes!("../../tests/fixtures/tiny.rsmt");

/// Reads values off the front of the fuzzer's input.
pub struct Reader<'a> {
    data: &'a [u8],
}

impl<'a> Reader<'a> {
    pub fn new(data: &'a [u8]) -> Reader<'a> {
        Reader { data }
    }
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
    pub fn u8(&mut self) -> u8 {
        match self.data.split_first() {
            Some((&b, rest)) => {
                self.data = rest;
                b
            }
            None => 0,
        }
    }
    pub fn u16(&mut self) -> u16 {
        u16::from_le_bytes([self.u8(), self.u8()])
    }
    pub fn u32(&mut self) -> u32 {
        u32::from_le_bytes([self.u8(), self.u8(), self.u8(), self.u8()])
    }
    pub fn u64(&mut self) -> u64 {
        (self.u32() as u64) | ((self.u32() as u64) << 32)
    }
    pub fn bool(&mut self) -> bool {
        self.u8() & 1 == 1
    }
    /// A float biased toward what breaks code: NaN, infinities, signed zeros, the extremes,
    /// arbitrary bit patterns, and (most often) a small value in [-32.768, 32.767].
    pub fn f32(&mut self) -> f32 {
        match self.u8() % 16 {
            0 => f32::NAN,
            1 => f32::INFINITY,
            2 => f32::NEG_INFINITY,
            3 => -0.0,
            4 => f32::MAX,
            5 => f32::MIN_POSITIVE / 2.0, // subnormal
            6 => f32::from_bits(self.u32()),
            _ => self.u16() as i16 as f32 / 1000.0,
        }
    }
    /// The rest of the input.
    pub fn rest(&mut self) -> &'a [u8] {
        std::mem::take(&mut self.data)
    }
}

/// The fixture's safetensors header (JSON) and the bytes after it.
pub fn tiny_parts() -> &'static (serde_json::Map<String, serde_json::Value>, &'static [u8]) {
    static PARTS: OnceLock<(serde_json::Map<String, serde_json::Value>, &'static [u8])> =
        OnceLock::new();
    PARTS.get_or_init(|| {
        let n = u64::from_le_bytes(TINY[..8].try_into().unwrap()) as usize;
        let header: serde_json::Map<String, serde_json::Value> =
            serde_json::from_slice(&TINY[8..8 + n]).unwrap();
        (header, &TINY[8 + n..])
    })
}

/// A safetensors file from a header and its data.
pub fn safetensors(header: &serde_json::Map<String, serde_json::Value>, data: &[u8]) -> Vec<u8> {
    let h = serde_json::to_vec(header).unwrap();
    let mut out = Vec::with_capacity(8 + h.len() + data.len());
    out.extend_from_slice(&(h.len() as u64).to_le_bytes());
    out.extend_from_slice(&h);
    out.extend_from_slice(data);
    out
}

/// The fixture with its manifest replaced by `manifest`.
pub fn tiny_with_manifest(manifest: &str) -> Vec<u8> {
    let (header, data) = tiny_parts();
    let mut h = header.clone();
    h.get_mut("__metadata__")
        .and_then(|m| m.as_object_mut())
        .unwrap()
        .insert("rsmt.manifest".into(), manifest.into());
    safetensors(&h, data)
}

/// Bundle bytes: any byte string given to the bundle reader is either a bundle that keeps every
/// promise of docs/bundle.md or a clear error, never a panic, a hang or an out-of-memory.
/// Seeds: the fixture with its ONNX graphs cut to a few bytes (the reader does not parse ONNX;
/// `manifest` and `sequence` cover the graphs), so mutations land in the header and tensors; as
/// format 2 (digests, rotation ranges; also with f16 style caches) and as format 1 (no digests,
/// so mutated tensor bytes reach the content rules).
pub mod bundle {
    use rsmt::bundle::{Bundle, FORMAT_VERSION, MIN_FORMAT_VERSION, ROT_UNIT_TOLERANCE};

    /// One input.
    pub fn run(data: &[u8]) {
        if let Ok(b) = Bundle::from_bytes(data) {
            let m = b.manifest();
            let v = b.format_version();
            assert!(
                (MIN_FORMAT_VERSION..=FORMAT_VERSION).contains(&v),
                "format {v}"
            );
            assert_eq!(b.verified(), v >= 2);
            if let Some(r) = b.rot_stats() {
                assert!(v >= 2, "rotation ranges in format {v}");
                assert_eq!(r.mean.len(), 4 * m.joint_count());
                assert_eq!(r.range.len(), m.joint_count());
                for j in 0..m.joint_count() {
                    let q = r.mean_of(j).expect("a mean per joint");
                    let n = q.iter().map(|x| x * x).sum::<f32>().sqrt();
                    assert!((n - 1.0).abs() <= ROT_UNIT_TOLERANCE, "joint {j}: norm {n}");
                    assert!((0.0..=std::f32::consts::PI).contains(&r.range[j]));
                    let a = r.angle_from_mean(j, q).expect("an angle");
                    assert!(
                        a.is_finite() && a <= 1e-2,
                        "joint {j}: the mean is {a} rad from itself"
                    );
                }
            }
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
    }
}

/// Manifests: the fixture's tensors under a mutated manifest. A manifest the reader accepts must
/// also build, dry-run and animate (a character steps through a short transition with finite
/// poses), or fail with an error; nothing may panic.
pub mod manifest {
    use super::tiny_with_manifest;
    use rsmt::bundle::Bundle;
    use rsmt::character::{Character, Start};
    use rsmt::model::Model;
    use std::sync::Arc;

    /// One input.
    pub fn run(data: &[u8]) {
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
    }
}

/// BVH text: the reader gives a take whose arrays agree with its hierarchy and frame count, or
/// an error; a take it accepts runs forward kinematics and writes back out without panicking,
/// and what it writes reads back with the same hierarchy and frame count.
pub mod bvh {
    use rsmt::geometry::EulerOrder;
    use rsmt_cli::bvh::Bvh;

    /// One input.
    pub fn run(data: &[u8]) {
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
    }
}

/// glTF bytes (`rsmt_cli::gltf`): the file reads or errors; one that reads is written as a GLB
/// that reads back; its skin, when it has one, matches the fixture model or errors, and its
/// animation reads as a clip of finite poses or errors.
pub mod gltf {
    use std::sync::OnceLock;

    use rsmt::model::Model;
    use rsmt_cli::gltf::{Asset, Character};

    use super::TINY;

    fn model() -> &'static Model {
        static M: OnceLock<Model> = OnceLock::new();
        M.get_or_init(|| Model::from_bytes(TINY).expect("the fixture loads"))
    }

    /// One input.
    pub fn run(data: &[u8]) {
        let Ok(asset) = Asset::from_slice(data, None) else {
            return;
        };
        if let Ok(glb) = asset.to_glb() {
            let back = Asset::from_slice(&glb, None).expect("a written GLB reads back");
            assert_eq!(back.root.nodes.len(), asset.root.nodes.len());
        }
        let Ok(c) = Character::new(asset, None, model()) else {
            return;
        };
        if let Ok(clip) = c.clip(model()) {
            assert!(clip.frames >= 1 && clip.fps > 0.0);
            assert!(clip.poses.iter().all(|x| x.is_finite()));
        }
    }
}

/// The saved state of character `c` (`rsmt_save_state`), or `None` when it has none (a
/// destroyed or foreign handle).
pub fn saved_state(c: u64) -> Option<Vec<u8>> {
    use rsmt::ffi::RsmtStatus as S;
    use rsmt::ffi::character::rsmt_save_state;
    let mut need = 0usize;
    // A size query succeeds (ABI 1.4; a library before it said BUFFER_TOO_SMALL).
    let s = unsafe { rsmt_save_state(c, std::ptr::null_mut(), 0, &mut need) };
    if s != S::Ok && s != S::BufferTooSmall {
        return None;
    }
    let mut b = vec![0u8; need];
    let s = unsafe { rsmt_save_state(c, b.as_mut_ptr().cast(), b.len(), &mut need) };
    (s == S::Ok).then_some(b)
}

/// Style clips through the C API: any shape (frames, floats per pose, struct size), frame rate,
/// convention and pose values, including NaN, infinities, huge and negative numbers. The call
/// returns a documented status; a style it accepts is usable (a character steps with it and its
/// poses stay finite, the same as a twin given the style `rsmt_create_style` made), and a failed
/// `rsmt_set_style_clip` leaves the character's saved state byte-identical and its motion its
/// twin's.
pub mod style_clip {
    use std::sync::OnceLock;

    use super::{Reader, TINY};
    use rsmt::ffi::RsmtStatus as S;
    use rsmt::ffi::character::*;
    use rsmt::ffi::model::*;
    use rsmt::ffi::style::*;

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

    /// One input.
    pub fn run(data: &[u8]) {
        let f = fixture();
        let n = f.pose_floats;
        let mut r = Reader::new(data);
        // Shape: usually the model's pose size and a frame count near the accepted range.
        let pose_floats = match r.u8() % 4 {
            0 => r.u32(),
            1 => (n as u32).wrapping_add(r.u8() as u32).wrapping_sub(128),
            _ => n as u32,
        };
        // Mostly short clips near the accepted minimum (encoding cost grows with the length).
        let frames = match r.u8() % 4 {
            0 => r.u32(),
            1 => r.u8() as u32,
            _ => 8 + r.u8() as u32 % 32,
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
            retarget: 0, // the model's own layout (retargeting has its own tests)
        };
        let mut style = 0;
        let s = unsafe { rsmt_create_style(f.model, &view, &mut style) };
        let a = character(f);
        let twin = character(f);
        let before = saved(a);
        let r2 = unsafe { rsmt_set_style_clip(a, &view) };
        assert_eq!(s, r2, "create_style and set_style_clip disagree");
        if s == S::Ok {
            assert_eq!(rsmt_set_style(twin, style), S::Ok);
            assert_eq!(rsmt_destroy_style(style), S::Ok);
        } else {
            assert!(
                matches!(
                    s,
                    S::NullArgument
                        | S::WrongSize
                        | S::InvalidArgument
                        | S::NotFinite
                        | S::Inference
                ),
                "unexpected status {s:?}"
            );
            assert_eq!(style, 0, "out written on error");
            assert_eq!(
                saved(a),
                before,
                "a failed set_style_clip changed the character"
            );
        }
        // The two characters (one given the clip, the other the style made from it, or neither
        // after a failure) move identically, with finite poses.
        for _ in 0..2 {
            let pa = step(a, n);
            let pb = step(twin, n);
            assert!(pa.iter().all(|v| v.is_finite()), "non-finite pose");
            assert_eq!(pa, pb);
        }
        for c in [a, twin] {
            assert_eq!(rsmt_destroy_character(c), S::Ok);
        }
    }

    /// The character's saved state (it must have one).
    fn saved(c: u64) -> Vec<u8> {
        super::saved_state(c).expect("a live character saves its state")
    }
}

/// A sequence of C-API calls decoded from the input, through the real `extern "C"` functions:
/// create, destroy and destroy_all, targets, styles, phase, pushed frames, step, advance,
/// batch, save and restore, with live, destroyed, null, foreign and wrong-kind handles and
/// broken sizes and pointers. Every call must return a documented status (never a panic), a
/// successful step must give finite poses, and a failed call must not change the character (its
/// saved state is the same before and after).
pub mod sequence {
    use std::ffi::c_void;
    use std::ptr::{null, null_mut};

    use super::{Reader, TINY};
    use rsmt::ffi::RsmtStatus as S;
    use rsmt::ffi::character::*;
    use rsmt::ffi::handles::{HandleKind, pack, unpack};
    use rsmt::ffi::model::*;
    use rsmt::ffi::style::*;
    use rsmt::ffi::{RsmtModel, rsmt_destroy_all};

    struct World {
        model: RsmtModel,
        /// The loaded model itself: `destroy_all` re-registers it under a new handle, as a
        /// fresh load of the same bytes would give (loading is the `bundle` and `manifest`
        /// targets' work, and at tens of milliseconds it would be most of this one's time).
        loaded: std::sync::Arc<rsmt::model::Model>,
        n: usize,
        np: usize,
        /// Every handle seen (live or not), and a few that never were.
        handles: Vec<u64>,
        chars: Vec<u64>,
        blobs: Vec<Vec<u8>>,
        /// The walk clip: a base for poses.
        walk: Vec<f32>,
    }

    /// The tiny model with its weight matrices held as `weights` (`RSMT_WEIGHTS_*`).
    fn load(weights: u32) -> RsmtModel {
        let mut m = 0;
        let options = RsmtModelOptions {
            weights,
            ..Default::default()
        };
        assert_eq!(
            unsafe {
                rsmt_load_model_from_memory_with_options(
                    TINY.as_ptr(),
                    TINY.len(),
                    &options,
                    &mut m,
                )
            },
            S::Ok
        );
        m
    }

    impl World {
        fn new(weights: u32) -> World {
            let model = load(weights);
            let mut info = RsmtModelInfo {
                struct_size: std::mem::size_of::<RsmtModelInfo>() as u32,
                ..Default::default()
            };
            assert_eq!(unsafe { rsmt_get_model_info(model, &mut info) }, S::Ok);
            let m = get_model(model).unwrap();
            let (_, walk) = m.bundle().start_clip("walk").unwrap();
            World {
                model,
                loaded: m.clone(),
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
            super::saved_state(c)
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

    fn program(w: &mut World, r: &mut Reader) {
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
                    // destroy_all (rarely): every handle goes stale.
                    let s = rsmt_destroy_all();
                    w.chars.clear();
                    w.model = rsmt::ffi::model::MODELS
                        .insert_arc(w.loaded.clone())
                        .expect("registers");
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
            if std::env::var_os("RSMT_FUZZ_TRACE").is_some() {
                let why = if s == S::Ok {
                    String::new()
                } else {
                    rsmt::ffi::status::last_error()
                };
                eprintln!("op {op:2} on {c:#018x}: {s:?} {why}");
            }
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

    /// One input.
    pub fn run(data: &[u8]) {
        thread_local! {
            /// One world per weight format: f32, f16 and bf16.
            static WORLDS: std::cell::RefCell<[Option<World>; 3]> =
                const { std::cell::RefCell::new([None, None, None]) };
        }
        // The first byte picks the weights: f32 for half the inputs, f16 or bf16 for the rest.
        let (format, data) = match data.split_first() {
            Some((b, rest)) => ([0, 0, 1, 2][*b as usize % 4], rest),
            None => (0, data),
        };
        WORLDS.with(|cell| {
            let mut worlds = cell.borrow_mut();
            let w = worlds[format].get_or_insert_with(|| World::new(format as u32));
            // Another world's `destroy_all` left this one's model handle stale.
            if get_model(w.model).is_err() {
                w.model = rsmt::ffi::model::MODELS
                    .insert_arc(w.loaded.clone())
                    .expect("registers");
            }
            let mut r = Reader::new(data);
            program(w, &mut r);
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
    }
}
