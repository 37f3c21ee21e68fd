//! The Rust `Character` against the Python reference roll-outs (docs/bundle.md §7), plus the
//! properties the golden scenarios make easy to check: batch = one by one, save/restore
//! mid-transition, and invalid calls leaving no trace.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::collections::HashMap;
use std::sync::Arc;

use rsmt::batch::{BatchScratch, step_batch};
use rsmt::character::{Character, Start, StepFlags};
use rsmt::model::Model;
use rsmt::style::Style;
use safetensors::SafeTensors;
use serde_json::Value;

const CASES: [&str; 3] = ["plain", "retarget", "pushed"];

/// Counts allocations per thread (tests run in parallel threads).
struct Counting;
thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}
fn bump() {
    let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
}
fn allocs() -> usize {
    ALLOCS.with(|c| c.get())
}
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        bump();
        unsafe { System.alloc(l) }
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        bump();
        unsafe { System.alloc_zeroed(l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        bump();
        unsafe { System.realloc(p, l, n) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
}
#[global_allocator]
static COUNTING: Counting = Counting;

fn fixture(name: &str) -> Vec<u8> {
    std::fs::read(format!(
        "{}/tests/fixtures/{name}",
        env!("CARGO_MANIFEST_DIR")
    ))
    .expect("fixture")
}

fn model() -> Arc<Model> {
    Arc::new(Model::from_bytes(&fixture("tiny.rsmt")).expect("tiny.rsmt loads"))
}

struct Golden {
    style: String,
    ops: Vec<Value>,
    tensors: HashMap<String, Vec<f32>>,
}

fn golden(case: &str) -> Golden {
    let bytes = fixture(&format!("golden_{case}.safetensors"));
    let (_, meta) = SafeTensors::read_metadata(&bytes).unwrap();
    let md = meta.metadata().clone().unwrap_or_default();
    let g: Value = serde_json::from_str(&md["rsmt.golden"]).unwrap();
    assert_eq!(g["bundle"], "tiny.rsmt");
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let tensors = st
        .tensors()
        .into_iter()
        .map(|(name, v)| {
            assert_eq!(v.dtype(), safetensors::Dtype::F32, "{name}");
            let data = v
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            (name, data)
        })
        .collect();
    Golden {
        style: g["style"].as_str().unwrap().to_string(),
        ops: g["ops"].as_array().unwrap().clone(),
        tensors,
    }
}

/// One golden scenario being played: apply ops until a step is due.
struct Player<'a> {
    g: &'a Golden,
    at: usize,
    left: usize,
    expect: Option<String>,
}

impl<'a> Player<'a> {
    fn new(g: &'a Golden) -> Player<'a> {
        Player {
            g,
            at: 0,
            left: 0,
            expect: None,
        }
    }

    fn create(&mut self, m: &Arc<Model>, seed: u64) -> Character {
        let op = &self.g.ops[0];
        assert_eq!(op["op"], "create");
        self.at = 1;
        let mut ch = match op.get("start") {
            Some(s) => Character::new(m.clone(), Start::Builtin(s.as_str().unwrap()), seed),
            None => Character::new(
                m.clone(),
                Start::History(&self.g.tensors[op["history"].as_str().unwrap()]),
                seed,
            ),
        }
        .unwrap();
        ch.set_style(Style::builtin(m, &self.g.style).unwrap())
            .unwrap();
        ch
    }

    /// Applies ops up to the next step; returns false when the scenario is over.
    fn due(&mut self, ch: &mut Character) -> bool {
        while self.left == 0 {
            let Some(op) = self.g.ops.get(self.at) else {
                return false;
            };
            self.at += 1;
            let t = |k: &str| -> &[f32] { &self.g.tensors[op[k].as_str().unwrap()] };
            match op["op"].as_str().unwrap() {
                "push" => ch.push_frames(t("poses")).unwrap(),
                "set_phase" => ch.set_phase(t("phase")).unwrap(),
                "set_target" => {
                    let secs = op["seconds"].as_f64().unwrap() as f32;
                    ch.set_target_with_noise(
                        t("target"),
                        Some(t("target_prev")),
                        None,
                        secs,
                        t("noise"),
                    )
                    .unwrap();
                }
                "step" => {
                    self.left = op["frames"].as_u64().unwrap() as usize;
                    self.expect = Some(op["expect"].as_str().unwrap().to_string());
                }
                other => panic!("unknown golden op {other}"),
            }
        }
        true
    }
}

/// Plays a scenario one step at a time; returns every expect tensor name with the poses got.
fn play(g: &Golden, m: &Arc<Model>) -> Vec<(String, Vec<f32>)> {
    let mut p = Player::new(g);
    let mut ch = p.create(m, 0);
    let n = ch.pose_floats();
    let mut got: Vec<(String, Vec<f32>)> = Vec::new();
    let mut out = vec![0.0; n];
    while p.due(&mut ch) {
        ch.step(&mut out).unwrap();
        let name = p.expect.clone().unwrap();
        match got.last_mut() {
            Some((k, v)) if *k == name => v.extend_from_slice(&out),
            _ => got.push((name, out.clone())),
        }
        p.left -= 1;
    }
    got
}

struct Worst {
    pos: f32,
    quat: f32,
    /// (excess over tolerance, expect tensor, frame, index, got, expected)
    fail: Option<(f32, String, usize, usize, f32, f32)>,
}

/// Compares poses within bundle.md §7: |got − exp| ≤ 1e-4 + 1e-4·|exp|, quaternions up to sign.
fn compare(name: &str, got: &[f32], exp: &[f32], n: usize, w: &mut Worst) {
    assert_eq!(
        got.len(),
        exp.len(),
        "{name}: {} floats got, {} expected",
        got.len(),
        exp.len()
    );
    let mut check = |frame: usize, i: usize, g: f32, e: f32, is_quat: bool| {
        let err = (g - e).abs();
        if is_quat {
            w.quat = w.quat.max(err);
        } else {
            w.pos = w.pos.max(err);
        }
        let excess = err - (1e-4 + 1e-4 * e.abs());
        if excess > 0.0 && w.fail.as_ref().is_none_or(|f| excess > f.0) {
            w.fail = Some((excess, name.to_string(), frame, i, g, e));
        }
    };
    for (f, (gp, ep)) in got.chunks_exact(n).zip(exp.chunks_exact(n)).enumerate() {
        for i in (0..3).chain(7..10) {
            check(f, i, gp[i], ep[i], false);
        }
        let mut o = 3;
        while o + 4 <= n {
            let dot: f32 = (0..4).map(|k| gp[o + k] * ep[o + k]).sum();
            let s = if dot < 0.0 { -1.0 } else { 1.0 };
            for k in 0..4 {
                check(f, o + k, s * gp[o + k], ep[o + k], true);
            }
            o = if o == 3 { 10 } else { o + 4 };
        }
    }
}

fn golden_case(case: &str) {
    let m = model();
    let g = golden(case);
    let n = m.manifest().pose_floats();
    let got = play(&g, &m);
    let mut w = Worst {
        pos: 0.0,
        quat: 0.0,
        fail: None,
    };
    let mut moved = 0.0f32;
    for (name, poses) in &got {
        compare(name, poses, &g.tensors[name], n, &mut w);
        let xs: Vec<f32> = poses.chunks_exact(n).map(|p| p[0].hypot(p[2])).collect();
        moved = moved.max(
            xs.iter().cloned().fold(f32::MIN, f32::max)
                - xs.iter().cloned().fold(f32::MAX, f32::min),
        );
    }
    // Informational: joint world positions by FK, metres.
    let lay = m.layout();
    let j = lay.joints;
    let (mut ga, mut ra) = (vec![glam::Vec3::ZERO; j], vec![glam::Quat::IDENTITY; j]);
    let (mut gb, mut rb) = (ga.clone(), ra.clone());
    let mut joint_err = 0.0f32;
    for (name, poses) in &got {
        for (a, b) in poses.chunks_exact(n).zip(g.tensors[name].chunks_exact(n)) {
            rsmt::features::pose_to_global(&lay.skel, a, &mut ga, &mut ra);
            rsmt::features::pose_to_global(&lay.skel, b, &mut gb, &mut rb);
            for k in 0..j {
                joint_err = joint_err.max((ga[k] - gb[k]).length() / lay.scale);
            }
        }
    }
    println!("golden {case}: max joint position error {joint_err:.3e} m");
    println!(
        "golden {case}: max |err| positions {:.3e} m, quaternions {:.3e} (root spread {moved:.3} m)",
        w.pos, w.quat
    );
    if let Some((excess, name, frame, i, got, exp)) = w.fail {
        panic!(
            "golden {case}: {name} frame {frame} value {i}: got {got}, expected {exp} (over tolerance by {excess:e}); \
             max |err| positions {:.3e}, quaternions {:.3e}",
            w.pos, w.quat
        );
    }
    assert!(
        moved > 0.05,
        "golden {case}: the roll-out should move (root spread {moved} m)"
    );
}

#[test]
fn golden_plain_transition_matches_the_python_reference() {
    golden_case("plain");
}

#[test]
fn golden_retarget_mid_transition_matches_the_python_reference() {
    golden_case("retarget");
}

#[test]
fn golden_pushed_history_matches_the_python_reference() {
    golden_case("pushed");
}

#[test]
fn batch_stepping_the_three_golden_scenarios_together_equals_one_by_one() {
    let m = model();
    let gs: Vec<Golden> = CASES.iter().map(|c| golden(c)).collect();
    let n = m.manifest().pose_floats();
    // The same schedule twice: one by one, then batched. Finished scenarios keep holding.
    let run = |batched: bool| -> Vec<Vec<f32>> {
        let mut players: Vec<Player> = gs.iter().map(Player::new).collect();
        let mut chars: Vec<Character> = players.iter_mut().map(|p| p.create(&m, 0)).collect();
        let mut outs = vec![0.0; chars.len() * n];
        let mut flags = vec![StepFlags::NONE; chars.len()];
        let mut scratch = BatchScratch::new();
        let mut frames: Vec<Vec<f32>> = Vec::new();
        loop {
            let mut any = false;
            for (p, c) in players.iter_mut().zip(chars.iter_mut()) {
                if p.due(c) {
                    p.left -= 1;
                    any = true;
                }
            }
            if !any {
                break;
            }
            if batched {
                let mut refs: Vec<&mut Character> = chars.iter_mut().collect();
                step_batch(&mut scratch, &mut refs, &mut outs, n, &mut flags).unwrap();
            } else {
                for (k, c) in chars.iter_mut().enumerate() {
                    flags[k] = c.step(&mut outs[k * n..(k + 1) * n]).unwrap();
                }
            }
            let mut row = outs.clone();
            row.extend(flags.iter().map(|f| f.bits() as f32));
            frames.push(row);
        }
        frames
    };
    let single = run(false);
    let batch = run(true);
    assert_eq!(single.len(), batch.len());
    let mut worst = 0.0f32;
    for (f, (a, b)) in single.iter().zip(&batch).enumerate() {
        assert_eq!(a[3 * n..], b[3 * n..], "frame {f}: flags differ");
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            let d = (x - y).abs();
            assert!(
                d <= 1e-5,
                "frame {f} value {i}: one by one {x}, batched {y}"
            );
            worst = worst.max(d);
        }
    }
    println!(
        "batch vs one by one over {} frames: max |difference| {worst:.3e}",
        single.len()
    );
}

fn plain_target(g: &Golden) -> (&[f32], &[f32], &[f32], f32) {
    (
        &g.tensors["target"],
        &g.tensors["target_prev"],
        &g.tensors["noise"],
        40.0 / 30.0,
    )
}

fn steps(ch: &mut Character, k: usize) -> Vec<f32> {
    let mut all = Vec::new();
    let mut out = vec![0.0; ch.pose_floats()];
    for _ in 0..k {
        let f = ch.step(&mut out).unwrap();
        all.extend_from_slice(&out);
        all.push(f.bits() as f32);
        let rm = ch.root_motion();
        all.extend_from_slice(&rm.delta_pos);
        all.push(rm.delta_yaw);
    }
    all
}

#[test]
fn save_and_restore_mid_transition_continues_identically() {
    let m = model();
    let g = golden("plain");
    let (t, tp, eps, secs) = plain_target(&g);
    let mut a = Character::new(m.clone(), Start::Builtin("walk"), 11).unwrap();
    a.set_phase(&g.tensors["phase"]).unwrap();
    a.set_target_with_noise(t, Some(tp), None, secs, eps)
        .unwrap();
    // Saved with the plan still pending (before the warm-up ran).
    let pending = a.save_state();
    steps(&mut a, 17);
    let mid = a.save_state();
    let rest = steps(&mut a, 30);

    // Into a fresh character of another seed and start history.
    let hist: Vec<f32> = m
        .bundle()
        .start_clip("walk")
        .unwrap()
        .1
        .iter()
        .map(|x| x * 1.01)
        .collect();
    let mut b = Character::new(m.clone(), Start::History(&hist), 99).unwrap();
    b.restore_state(&mid).unwrap();
    assert_eq!(
        steps(&mut b, 30),
        rest,
        "restored mid-transition: the next 30 frames differ"
    );

    // The pending blob replays the whole transition.
    let mut c = Character::new(m.clone(), Start::Builtin("walk"), 5).unwrap();
    c.restore_state(&pending).unwrap();
    let mut whole = steps(&mut c, 17);
    assert_eq!(
        c.save_state(),
        mid,
        "17 frames after the pending blob, the state equals the mid blob"
    );
    whole.extend(steps(&mut c, 30));
    let mut a2 = Character::new(m.clone(), Start::Builtin("walk"), 11).unwrap();
    a2.restore_state(&pending).unwrap();
    assert_eq!(steps(&mut a2, 47), whole);

    // The RNG stream is part of the state: the next drawn noise matches.
    let mut d = Character::new(m.clone(), Start::Builtin("walk"), 123).unwrap();
    d.set_target(t, Some(tp), None, 1.0).unwrap();
    steps(&mut d, 5);
    let blob = d.save_state();
    d.set_target(tp, None, Some([0.3, 0.0, 1.0]), 0.8).unwrap();
    let after = steps(&mut d, 12);
    let mut e = Character::new(m, Start::Builtin("walk"), 7).unwrap();
    e.restore_state(&blob).unwrap();
    e.set_target(tp, None, Some([0.3, 0.0, 1.0]), 0.8).unwrap();
    assert_eq!(
        steps(&mut e, 12),
        after,
        "after restore, a seeded set_target draws the same noise"
    );
}

#[test]
fn restoring_a_blob_of_another_model_or_a_damaged_blob_leaves_the_character_untouched() {
    let m = model();
    let other = model(); // the same file loaded twice: same fingerprint, accepted
    let g = golden("plain");
    let (t, tp, eps, secs) = plain_target(&g);
    let mut a = Character::new(m.clone(), Start::Builtin("walk"), 1).unwrap();
    a.set_target_with_noise(t, Some(tp), None, secs, eps)
        .unwrap();
    steps(&mut a, 5);
    let blob = a.save_state();
    let mut b = Character::new(other, Start::Builtin("walk"), 2).unwrap();
    b.restore_state(&blob).unwrap();
    let before = a.save_state();
    for bad in [
        &blob[..blob.len() / 2],
        &blob[..0],
        &[b'R', b'S', b'M', b'T', 9, 9, 9, 9][..],
    ] {
        assert!(
            a.restore_state(bad).is_err(),
            "a {}-byte blob should be rejected",
            bad.len()
        );
    }
    let mut flipped = blob.clone();
    let k = flipped.len() / 3;
    flipped[k] ^= 0x10;
    let e = a.restore_state(&flipped).unwrap_err();
    assert!(e.to_string().contains("damaged"), "got {e}");
    assert_eq!(
        a.save_state(),
        before,
        "a failed restore changed the character"
    );
    assert_eq!(steps(&mut a, 10), steps(&mut b, 10));
}

#[test]
fn an_invalid_set_target_leaves_the_next_steps_identical_to_never_calling_it() {
    let m = model();
    let g = golden("plain");
    let (t, tp, eps, secs) = plain_target(&g);
    let mut clean = Character::new(m.clone(), Start::Builtin("walk"), 42).unwrap();
    let mut dirty = Character::new(m, Start::Builtin("walk"), 42).unwrap();
    for c in [&mut clean, &mut dirty] {
        c.set_target_with_noise(t, Some(tp), None, secs, eps)
            .unwrap();
    }
    let a = steps(&mut clean, 8);
    let b = steps(&mut dirty, 8);
    assert_eq!(a, b);
    let mut nan = t.to_vec();
    nan[20] = f32::NAN;
    let bad: Vec<rsmt::error::Result<StepFlags>> = vec![
        dirty.set_target(t, Some(tp), None, 0.0),
        dirty.set_target(t, Some(tp), None, -0.5),
        dirty.set_target(t, Some(tp), None, f32::INFINITY),
        dirty.set_target(t, Some(tp), None, f32::NAN),
        dirty.set_target(&nan, Some(tp), None, 1.0),
        dirty.set_target(t, Some(&nan), None, 1.0),
        dirty.set_target(&t[..50], Some(tp), None, 1.0),
        dirty.set_target(t, Some(tp), Some([0.0, 0.0, 1.0]), 1.0),
        dirty.set_target(t, None, Some([f32::NAN, 0.0, 0.0]), 1.0),
        dirty.set_target_with_noise(t, Some(tp), None, 1.0, &eps[1..]),
        dirty.set_target_with_noise(t, Some(tp), None, 0.0, eps),
    ];
    for (k, r) in bad.iter().enumerate() {
        assert!(r.is_err(), "invalid set_target #{k} was accepted: {r:?}");
    }
    // The transition goes on as if nothing happened, and the noise stream was not drawn from.
    assert_eq!(
        steps(&mut clean, 12),
        steps(&mut dirty, 12),
        "mid-transition frames differ"
    );
    for c in [&mut clean, &mut dirty] {
        c.set_target(tp, None, Some([0.0, 0.0, 1.3]), 0.7).unwrap();
    }
    assert_eq!(
        steps(&mut clean, 25),
        steps(&mut dirty, 25),
        "frames after a seeded re-target differ"
    );
}

#[test]
fn set_target_reports_a_clamped_duration_and_runs_the_clamped_length() {
    let m = model();
    let g = golden("plain");
    let (t, tp, eps, _) = plain_target(&g);
    let mut c = Character::new(m, Start::Builtin("walk"), 3).unwrap();
    assert_eq!(
        c.set_target_with_noise(t, Some(tp), None, 10.0, eps)
            .unwrap(),
        StepFlags::CLAMPED
    );
    assert_eq!(c.frames_left(), 80);
    let mut out = vec![0.0; c.pose_floats()];
    let mut arrived_at = None;
    for k in 0..85 {
        let f = c.step(&mut out).unwrap();
        if f.contains(StepFlags::ARRIVED) {
            assert!(f.contains(StepFlags::CLAMPED), "frame {k}: {f:?}");
            arrived_at = Some(k);
        }
    }
    assert_eq!(
        arrived_at,
        Some(79),
        "a clamped 80-frame transition arrives on its 80th frame"
    );
    assert_eq!(c.flags(), StepFlags::HOLDING);
}

#[test]
fn a_steady_state_step_allocates_no_more_than_the_bare_tract_run() {
    use rsmt::nets::{Sizes, io};
    let m = model();
    let g = golden("plain");
    let (t, tp, eps, secs) = plain_target(&g);
    let n = m.manifest().pose_floats();
    let mut out = vec![0.0; n];

    // The step graph alone with inputs of the same shapes: allocations of one warm run.
    let style = Style::builtin(&m, "neutral").unwrap();
    let bare_run = |batch: usize| {
        let sizes = Sizes {
            batch,
            frames: 0,
            style_frames: style.style_frames(),
        };
        // The plan up to four characters of one style run: the per-row one.
        let step = &m.nets().step;
        let mut data: Vec<Vec<f32>> = (0..io::step::INPUTS)
            .map(|i| vec![0.0; step.input_len(i, &sizes).unwrap()])
            .collect();
        for (k, c) in style.caches().iter().enumerate() {
            let rows = data[io::step::FILM_FIRST + k].len() / c.len();
            data[io::step::FILM_FIRST + k] = c.repeat(rows);
        }
        let refs: Vec<&[f32]> = data.iter().map(Vec::as_slice).collect();
        let mut st = step.spawn().unwrap();
        for _ in 0..3 {
            st.run(&sizes, &refs).unwrap();
        }
        let a0 = allocs();
        st.run(&sizes, &refs).unwrap();
        allocs() - a0
    };
    let bare = bare_run(1);
    let bare3 = bare_run(3);

    let mut c = Character::new(m.clone(), Start::Builtin("walk"), 1).unwrap();
    c.set_target_with_noise(t, Some(tp), None, secs, eps)
        .unwrap();
    for _ in 0..3 {
        c.step(&mut out).unwrap();
    }
    let a0 = allocs();
    c.step(&mut out).unwrap();
    let one = allocs() - a0;
    assert!(
        one <= bare,
        "Character::step made {one} allocations, the bare tract run {bare}"
    );

    let mut h = Character::new(m.clone(), Start::Builtin("walk"), 1).unwrap();
    h.step(&mut out).unwrap();
    let a0 = allocs();
    h.step(&mut out).unwrap();
    assert_eq!(allocs() - a0, 0, "a holding step allocated");

    let mut chars: Vec<Character> = (0..3)
        .map(|s| Character::new(m.clone(), Start::Builtin("walk"), s).unwrap())
        .collect();
    for ch in &mut chars {
        ch.set_target_with_noise(t, Some(tp), None, secs, eps)
            .unwrap();
    }
    let mut scratch = BatchScratch::new();
    let mut outs = vec![0.0; 3 * n];
    let mut flags = vec![StepFlags::NONE; 3];
    let mut refs: Vec<&mut Character> = chars.iter_mut().collect();
    for _ in 0..3 {
        step_batch(&mut scratch, &mut refs, &mut outs, n, &mut flags).unwrap();
    }
    let a0 = allocs();
    step_batch(&mut scratch, &mut refs, &mut outs, n, &mut flags).unwrap();
    let batched = allocs() - a0;
    assert!(
        batched <= bare3,
        "step_batch of 3 made {batched} allocations, the bare tract run at batch 3 {bare3}"
    );
    println!(
        "allocations per step: bare tract run {bare} (batch 3: {bare3}), Character::step {one}, \
         step_batch(3) {batched}"
    );
}
