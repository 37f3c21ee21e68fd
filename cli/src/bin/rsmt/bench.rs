//! `rsmt bench`: the step's cost per character at batch 1, 16, 64 and 256 on one thread, the
//! machine's roofline (tract's own MatMul, memory bandwidth), style encoding, re-planning and
//! load times, and the allocations of one steady-state step, as one JSON file. With
//! `--threads N`, also the characters per second of a batch job (`rsmt::job`) at batch 64 and
//! 256 on 1 to N worker threads of the bench's own pool (standing in for an engine's), beside
//! `step_batch` on one thread, measured in turn in the same run.
//!
//! `benches/onnxruntime_peer.py --merge OUT.json` then fills the onnxruntime and OpenBLAS keys
//! (`ort_us_per_char`, `ratio_vs_ort`, `fraction_of_peak`, `peak.openblas_sgemm_gflops`), which
//! this command writes as `null`.

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Barrier};
use std::time::Instant;

use clap::Args;
use serde_json::{Value, json};
use tract_onnx::prelude::*;

use rsmt::batch::{BatchScratch, prepare_batch, step_batch};
use rsmt::bundle::Manifest;
use rsmt::character::{Character, Start, StepFlags};
use rsmt::job::BatchJob;
use rsmt::model::{Model, ModelOptions};
use rsmt::nets::{Sizes, WeightFormat};
use rsmt::style::Style;

use crate::CliError;
use crate::motion::{read_input, show};

/// The global allocator of the `rsmt` binary: the system allocator, counting every allocation
/// (`alloc`, `alloc_zeroed` and `realloc` calls) so that the bench can report them per step.
pub struct CountingAlloc;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: every call is forwarded unchanged to the system allocator.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

fn allocations() -> u64 {
    ALLOCATIONS.load(Ordering::Relaxed)
}

/// The batch sizes of the `step` table.
pub const BATCHES: [usize; 4] = [1, 16, 64, 256];

#[derive(Args, Debug)]
#[command(after_help = "\
Runs on one thread, but for --threads. Build with `--profile bench` (or `--release`): the dev \
profile's own code is barely optimised. Then run benches/onnxruntime_peer.py --bundle X.rsmt --merge OUT.json for the \
onnxruntime and OpenBLAS numbers.")]
pub struct BenchArgs {
    /// Model bundle; default: the model embedded in this build.
    #[arg(long, value_name = "X.rsmt")]
    pub bundle: Option<PathBuf>,
    /// Where to write the JSON results.
    #[arg(long, value_name = "OUT.json")]
    pub json: PathBuf,
    /// Timed steady-state frames per batch size.
    #[arg(long, default_value_t = 40, value_parser = clap::value_parser!(u32).range(3..))]
    pub frames: u32,
    /// A few frames per measurement and a small roofline, for tests (the numbers are noisy).
    #[arg(long)]
    pub quick: bool,
    /// The clock of every time: `wall`, or `thread` (this thread's CPU time, which leaves out
    /// the time other processes take on a busy machine; pass the same to the peer script).
    #[arg(long, value_enum, default_value_t = Clock::Wall)]
    pub clock: Clock,
    /// How the networks hold their weight matrices. With f16 or bf16 the JSON's `bundle` also
    /// gets `weights` and `drift_cm` (the largest joint distance from the f32 model's poses
    /// over a 40-frame transition).
    #[arg(long, value_name = "f32|f16|bf16", default_value = "f32", value_parser = crate::parse_weights)]
    pub weights: WeightFormat,
    /// Also time a batch job's parts on 1 to N worker threads (the bench's own pool, standing
    /// in for an engine's) at batch 64 and 256: the JSON's `threads` gets the characters per
    /// second for each worker count (wall clock, whatever `--clock`), measured in turn with
    /// `step_batch` on one thread in the same run.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=64))]
    pub threads: Option<u32>,
    /// Print nothing but errors.
    #[arg(short, long)]
    pub quiet: bool,
}

/// The clock of the step times.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Clock {
    Wall,
    Thread,
}

impl Clock {
    /// Seconds since an arbitrary origin.
    fn now(self) -> f64 {
        match self {
            Clock::Wall => {
                static ORIGIN: std::sync::OnceLock<Instant> = std::sync::OnceLock::new();
                ORIGIN.get_or_init(Instant::now).elapsed().as_secs_f64()
            }
            Clock::Thread => {
                let mut ts = libc::timespec {
                    tv_sec: 0,
                    tv_nsec: 0,
                };
                // SAFETY: `ts` is a valid, writable timespec; the clock id is a constant.
                let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
                if rc != 0 {
                    return f64::NAN;
                }
                ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
            }
        }
    }
}

fn fail(what: &str) -> impl Fn(rsmt::error::Error) -> CliError + '_ {
    move |e| CliError::fail(format!("{what}: {e}"))
}

fn tract_fail(what: &str) -> impl Fn(TractError) -> CliError + '_ {
    move |e| CliError::fail(format!("{what}: {e:#}"))
}

fn median(v: &mut [f64]) -> f64 {
    quantile(v, 0.5)
}

/// The `q` quantile by rank (nearest, no interpolation); `v` gets sorted.
fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return f64::NAN;
    }
    let i = ((v.len() - 1) as f64 * q).round() as usize;
    v[i.min(v.len() - 1)]
}

/// `machine`: the CPU model and its flags, from /proc/cpuinfo (empty strings elsewhere).
fn machine() -> Value {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let field = |key: &str| {
        info.lines()
            .find_map(|l| {
                let (k, v) = l.split_once(':')?;
                (k.trim() == key).then(|| v.trim().to_string())
            })
            .unwrap_or_default()
    };
    json!({ "cpu": field("model name"), "flags": field("flags") })
}

/// tract's optimised MatMul on `m × k` by a constant `k × n`, GFLOP/s (best of `reps` runs).
pub fn tract_matmul_gflops(
    m: usize,
    k: usize,
    n: usize,
    reps: usize,
    clock: Clock,
) -> TractResult<f64> {
    let mut model = TypedModel::default();
    let a = model.add_source("a", f32::fact([m, k]))?;
    let w = Tensor::from_shape(
        &[k, n],
        &(0..k * n)
            .map(|i| ((i % 97) as f32 - 48.0) / 97.0)
            .collect::<Vec<f32>>(),
    )?;
    let w = model.add_const("w", w)?;
    let axes: tract_onnx::tract_core::axes::AxesMapping = "mk,kn->mn".parse()?;
    let y = model.wire_node(
        "matmul",
        tract_onnx::tract_core::ops::einsum::EinSum::new(axes, f32::datum_type()),
        &[a, w],
    )?;
    model.select_output_outlets(&y)?;
    let plan = model.into_optimized()?.into_runnable()?;
    let mut state = plan.spawn()?;
    let input: TValue = Tensor::from_shape(&[m, k], &vec![0.5f32; m * k])?.into();
    let mut best = f64::INFINITY;
    for _ in 0..reps.max(1) + 1 {
        let t = clock.now();
        let out = state.run(tvec![input.clone()])?;
        best = best.min(clock.now() - t);
        drop(out);
    }
    Ok(2.0 * (m * k * n) as f64 / best / 1e9)
}

/// Read bandwidth of one thread over `bytes` bytes, GB/s (best of `reps` passes).
fn bandwidth_gbs(bytes: usize, reps: usize, clock: Clock) -> f64 {
    let words = bytes / 8;
    let buf: Vec<u64> = (0..words as u64).collect();
    let mut best = f64::INFINITY;
    let mut sink = 0u64;
    for _ in 0..reps.max(1) {
        let t = clock.now();
        // Eight independent lanes: the loop vectorises and is bound by memory, not by a chain
        // of dependent adds.
        let mut acc = [0u64; 8];
        for c in buf.chunks_exact(8) {
            for (a, x) in acc.iter_mut().zip(c) {
                *a = a.wrapping_add(*x);
            }
        }
        best = best.min(clock.now() - t);
        sink = sink.wrapping_add(acc.iter().fold(0, |s, x| s.wrapping_add(*x)));
    }
    std::hint::black_box(sink);
    (words * 8) as f64 / best / 1e9
}

/// FLOPs (2 per multiply-add) and bytes of f32 weights of one character-step, from tract's cost
/// model of the decluttered `step` graph at batch 1 (f16 initializers are folded to f32 there, as
/// at run time) with `style_frames` key/value frames.
fn step_cost(model: &Model, style_frames: usize) -> TractResult<(f64, f64)> {
    let bytes = model
        .bundle()
        .graph_bytes("step")
        .ok_or_else(|| TractError::msg("the bundle has no step graph"))?;
    let typed = rsmt::nets::onnx()
        .with_ignore_output_shapes(true)
        .model_for_read(&mut &bytes[..])?
        .into_typed()?
        .into_decluttered()?;
    let mut values = SymbolValues::default();
    for sym in typed.symbols.all_symbols() {
        match format!("{sym}").as_str() {
            "batch" => values.set(&sym, 1),
            "style_frames" => values.set(&sym, style_frames as i64),
            _ => {}
        }
    }
    let mut fma = 0f64;
    let mut weights = 0f64;
    for node in typed.nodes() {
        if let Some(c) = node.op_as::<tract_onnx::tract_core::ops::konst::Const>() {
            let t = c.val();
            if t.datum_type().is_float() && t.len() > 1 {
                weights += (t.len() * 4) as f64;
            }
            continue;
        }
        let facts = typed.node_input_facts(node.id)?;
        for (cost, count) in node.op.cost(&facts)? {
            if let tract_onnx::tract_core::ops::Cost::FMA(_) = cost {
                fma += count.eval(&values).to_i64()? as f64;
            }
        }
    }
    Ok((2.0 * fma, weights))
}

/// A walking clip of `frames` poses for the style encoder: a character's own transition.
fn style_clip(model: &Arc<Model>, frames: usize) -> Result<Vec<f32>, CliError> {
    let m = model.manifest();
    let start = m
        .starts
        .first()
        .ok_or_else(|| CliError::fail("the bundle has no start clip"))?;
    let mut ch =
        Character::new(model.clone(), Start::Builtin(start), 7).map_err(fail("character"))?;
    let n = m.pose_floats();
    let mut clip = Vec::with_capacity(frames * n);
    let mut target = vec![0f32; n];
    let mut out = vec![0f32; n];
    while clip.len() < frames * n {
        if !ch.is_in_transition() {
            retarget(&mut ch, &mut target, m)?;
        }
        ch.step(&mut out).map_err(fail("step"))?;
        clip.extend_from_slice(&out);
    }
    Ok(clip)
}

/// A new target 2 m ahead of the current pose, the longest duration the model takes.
fn retarget(ch: &mut Character, target: &mut [f32], m: &Manifest) -> Result<(), CliError> {
    target.copy_from_slice(ch.current_pose());
    target[2] += 2.0;
    let seconds = m.durations.max_frames as f32 / m.fps;
    ch.set_target(target, None, None, seconds)
        .map(|_| ())
        .map_err(fail("set_target"))
}

/// The largest distance (cm) between a joint of `compact`'s poses and of `reference`'s, over a
/// 40-frame transition 2 m ahead in each of the first three built-in styles (compact weights
/// are held to 1 cm: docs/ARCHITECTURE.md §8, tests/core/compact_weights.rs).
fn drift_cm(reference: &Arc<Model>, compact: &Arc<Model>) -> Result<f64, CliError> {
    use rsmt::features::pose_to_global;
    let m = reference.manifest();
    let lay = reference.layout();
    let start = m
        .starts
        .first()
        .ok_or_else(|| CliError::fail("the bundle has no start clip"))?;
    let j = lay.joints;
    let mut worst = 0f64;
    for style in m.styles.iter().take(3) {
        let mut poses = Vec::new();
        for model in [reference, compact] {
            let mut ch = Character::new(model.clone(), Start::Builtin(start), 3)
                .map_err(fail("character"))?;
            ch.set_style(Style::builtin(model, style).map_err(fail("style"))?)
                .map_err(fail("style"))?;
            let mut target = ch.current_pose().to_vec();
            target[2] += 2.0;
            ch.set_target(&target, None, None, 40.0 / m.fps)
                .map_err(fail("set_target"))?;
            let mut out = vec![0f32; lay.pose];
            let (mut gpos, mut grot) = (vec![glam::Vec3::ZERO; j], vec![glam::Quat::IDENTITY; j]);
            let mut all = Vec::new();
            for _ in 0..40 {
                ch.step(&mut out).map_err(fail("step"))?;
                pose_to_global(&lay.skel, &out, &mut gpos, &mut grot);
                all.extend_from_slice(&gpos);
            }
            poses.push(all);
        }
        for (a, b) in poses[0].iter().zip(&poses[1]) {
            worst = worst.max(f64::from(a.distance(*b)));
        }
    }
    Ok(worst)
}

struct StepTimes {
    median_us: f64,
    p90_us: f64,
    /// Allocations of one steady-state `step_batch` call (the last timed frame).
    allocs: u64,
}

/// `batch` characters on the first built-in start (seeds 0, 1, ...), and the pose size.
fn crowd(model: &Arc<Model>, batch: usize) -> Result<(Vec<Character>, usize), CliError> {
    let m = model.manifest();
    let start = m
        .starts
        .first()
        .ok_or_else(|| CliError::fail("the bundle has no start clip"))?;
    let chars = (0..batch)
        .map(|i| Character::new(model.clone(), Start::Builtin(start), i as u64))
        .collect::<Result<_, _>>()
        .map_err(fail("character"))?;
    Ok((chars, m.pose_floats()))
}

/// Times `frames` steady-state `step_batch` calls over `batch` characters of one built-in style
/// (frames right after a re-plan, which run the 8 warm-up steps, are not counted).
fn time_steps(
    model: &Arc<Model>,
    batch: usize,
    frames: usize,
    clock: Clock,
) -> Result<StepTimes, CliError> {
    let m = model.manifest();
    let (mut chars, n) = crowd(model, batch)?;
    let mut target = vec![0f32; n];
    let mut scratch = BatchScratch::new();
    let mut outs = vec![0f32; n * batch];
    let mut flags = vec![StepFlags(0); batch];
    let mut times = Vec::with_capacity(frames);
    let mut allocs = 0;
    let mut replanned = true;
    while times.len() < frames {
        for c in chars.iter_mut() {
            if !c.is_in_transition() {
                retarget(c, &mut target, m)?;
                replanned = true;
            }
        }
        let mut refs: Vec<&mut Character> = chars.iter_mut().collect();
        let a0 = allocations();
        let t = clock.now();
        step_batch(&mut scratch, &mut refs, &mut outs, n, &mut flags).map_err(fail("step"))?;
        let dt = clock.now() - t;
        let da = allocations() - a0;
        if !replanned {
            times.push(dt * 1e6 / batch as f64);
            allocs = da;
        }
        replanned = false;
    }
    Ok(StepTimes {
        median_us: median(&mut times.clone()),
        p90_us: quantile(&mut times, 0.9),
        allocs,
    })
}

/// Re-planning a crowd at once: `batch` characters all given new targets in the same frame.
/// Returns the median time (ms) of the `step_batch` call that plans them (target and phase
/// graphs, warm-up, the first step), of the same crowd's steady step, and of `prepare_batch`
/// doing the planning alone (the part a game can move off its thread).
fn time_replan(
    model: &Arc<Model>,
    batch: usize,
    rounds: usize,
    clock: Clock,
) -> Result<(f64, f64, f64), CliError> {
    let m = model.manifest();
    let (mut chars, n) = crowd(model, batch)?;
    let mut target = vec![0f32; n];
    let mut scratch = BatchScratch::new();
    let mut outs = vec![0f32; n * batch];
    let mut flags = vec![StepFlags(0); batch];
    let (mut replan, mut steady, mut prepare) = (Vec::new(), Vec::new(), Vec::new());
    for round in 0..rounds + 1 {
        for c in chars.iter_mut() {
            retarget(c, &mut target, m)?;
        }
        let mut refs: Vec<&mut Character> = chars.iter_mut().collect();
        let t = clock.now();
        if round % 2 == 1 {
            prepare_batch(&mut scratch, &mut refs).map_err(fail("prepare"))?;
            prepare.push((clock.now() - t) * 1e3);
        }
        step_batch(&mut scratch, &mut refs, &mut outs, n, &mut flags).map_err(fail("step"))?;
        let planned = (clock.now() - t) * 1e3;
        let t = clock.now();
        step_batch(&mut scratch, &mut refs, &mut outs, n, &mut flags).map_err(fail("step"))?;
        let dt = (clock.now() - t) * 1e3;
        // The first round warms the engines up.
        if round > 0 {
            steady.push(dt);
            if round % 2 == 0 {
                replan.push(planned);
            }
        }
    }
    Ok((
        median(&mut replan),
        median(&mut steady),
        median(&mut prepare),
    ))
}

/// Allocations inside the steady-state runs of the `step` graph that a batch of `batch`
/// characters of one style makes (one run per part of the batch, `rsmt::parts`), as the runtime
/// runs them ([`rsmt::nets::GraphState::run`] on zeros, which writes the inputs into its own
/// tensors and allocates nothing itself; allocation depends on shapes only): tract's. The
/// step plan is the one such a batch runs (the shared-style one where the model has it).
fn tract_step_allocs(model: &Model, batch: usize, style_frames: usize) -> rsmt::error::Result<u64> {
    let nets = model.nets();
    let step = nets.step_shared.as_ref().unwrap_or(&nets.step);
    let mut total = 0;
    for rows in rsmt::parts::rows_per_part(batch) {
        let mut st = step.spawn()?;
        let sizes = Sizes {
            batch: rows,
            frames: 0,
            style_frames,
        };
        let data = (0..step.inputs().len())
            .map(|i| Ok(vec![0f32; step.input_len(i, &sizes)?]))
            .collect::<rsmt::error::Result<Vec<_>>>()?;
        let refs: Vec<&[f32]> = data.iter().map(Vec::as_slice).collect();
        let mut counted = 0;
        for _ in 0..3 {
            let a0 = allocations();
            st.run(&sizes, &refs)?;
            counted = allocations() - a0;
        }
        total += counted;
    }
    Ok(total)
}

/// The batch sizes of the `threads` table.
pub const THREAD_BATCHES: [usize; 2] = [64, 256];

/// A pool of `workers` threads that run a job's parts: each frame, the first `active` of them
/// take part indices from a shared counter until none is left (an engine's parallel-for).
struct Pool<'a> {
    job: &'a BatchJob<Character>,
    start: Barrier,
    end: Barrier,
    next: AtomicUsize,
    parts: AtomicUsize,
    active: AtomicUsize,
    stop: AtomicBool,
}

impl Pool<'_> {
    fn worker(&self, id: usize) {
        loop {
            self.start.wait();
            if self.stop.load(Ordering::Acquire) {
                return;
            }
            if id < self.active.load(Ordering::Acquire) {
                let parts = self.parts.load(Ordering::Acquire);
                loop {
                    let k = self.next.fetch_add(1, Ordering::AcqRel);
                    if k >= parts {
                        break;
                    }
                    // A failed part is reported by finish.
                    let _ = self.job.run_part(k);
                }
            }
            self.end.wait();
        }
    }
}

/// Characters per second of `batch` characters of one built-in style, steady (re-targeted as
/// they arrive, as `time_steps` does; frames that re-plan are not counted), stepped in turn by
/// `step_batch` on this thread and by a batch job on 1 to `max_workers` threads of a pool;
/// medians over `frames` frames each, wall clock. The same crowd goes through every
/// configuration: they give the same bits, so the crowd's motion does not depend on the order.
fn time_threads(
    model: &Arc<Model>,
    batch: usize,
    frames: usize,
    max_workers: usize,
) -> Result<Value, CliError> {
    let m = model.manifest();
    let (chars, n) = crowd(model, batch)?;
    let mut chars: Vec<Option<Character>> = chars.into_iter().map(Some).collect();
    let mut target = vec![0f32; n];
    let mut scratch = BatchScratch::new();
    let mut outs = vec![0f32; n * batch];
    let mut flags = vec![StepFlags(0); batch];
    let job = BatchJob::<Character>::new();
    let pool = Pool {
        job: &job,
        start: Barrier::new(max_workers + 1),
        end: Barrier::new(max_workers + 1),
        next: AtomicUsize::new(0),
        parts: AtomicUsize::new(0),
        active: AtomicUsize::new(0),
        stop: AtomicBool::new(false),
    };
    // Configuration 0 is step_batch; w > 0 is the job on w workers.
    let mut times: Vec<Vec<f64>> = vec![Vec::new(); max_workers + 1];
    let mut parts_seen = 0;
    let mut failure = None;
    std::thread::scope(|s| {
        for id in 0..max_workers {
            let pool = &pool;
            s.spawn(move || pool.worker(id));
        }
        let mut frame = 0usize;
        while failure.is_none() && times.iter().any(|t| t.len() < frames) {
            let config = frame % (max_workers + 1);
            frame += 1;
            let mut replanned = false;
            for c in chars.iter_mut().flatten() {
                if !c.is_in_transition() {
                    if let Err(e) = retarget(c, &mut target, m) {
                        failure = Some(e);
                    }
                    replanned = true;
                }
            }
            let t = Instant::now();
            let mut frame_parts = 0;
            let r = if config == 0 {
                let mut refs: Vec<&mut Character> = chars.iter_mut().flatten().collect();
                step_batch(&mut scratch, &mut refs, &mut outs, n, &mut flags)
            } else {
                let items = chars
                    .iter_mut()
                    .map(|c| c.take().expect("back"))
                    .enumerate();
                match job.prepare_step(items, n) {
                    Ok(parts) => {
                        frame_parts = parts;
                        pool.parts.store(parts, Ordering::Release);
                        pool.next.store(0, Ordering::Release);
                        pool.active.store(config, Ordering::Release);
                        pool.start.wait();
                        pool.end.wait();
                        let mut bad = None;
                        let done = job.finish(|i, c, r| {
                            if let Err(e) = r {
                                bad.get_or_insert(e);
                            }
                            chars[i] = Some(c);
                        });
                        done.and(bad.map_or(Ok(()), Err))
                    }
                    Err(e) => Err(e),
                }
            };
            let dt = t.elapsed().as_secs_f64();
            if let Err(e) = r {
                failure = Some(CliError::fail(format!("threads, batch {batch}: {e}")));
            } else if !replanned && times[config].len() < frames {
                times[config].push(dt);
                if config > 0 {
                    parts_seen = frame_parts;
                }
            }
        }
        pool.stop.store(true, Ordering::Release);
        pool.start.wait();
    });
    if let Some(e) = failure {
        return Err(e);
    }
    let per_s = |t: &mut Vec<f64>| batch as f64 / median(t);
    let serial = per_s(&mut times[0]);
    let mut workers = serde_json::Map::new();
    let mut speedup = serde_json::Map::new();
    let one = per_s(&mut times[1]);
    for (w, t) in times.iter_mut().enumerate().skip(1) {
        let cps = per_s(t);
        workers.insert(w.to_string(), json!(cps));
        speedup.insert(w.to_string(), json!(cps / one));
    }
    Ok(json!({
        "parts": parts_seen,
        "step_batch_chars_per_s": serial,
        "chars_per_s": Value::Object(workers),
        "speedup_vs_1": Value::Object(speedup),
    }))
}

pub fn run(a: &BenchArgs) -> Result<(), CliError> {
    let say = |s: String| {
        if !a.quiet {
            eprintln!("{s}");
        }
    };
    let (bytes, source): (Vec<u8>, String) = match &a.bundle {
        Some(p) => (read_input(p, "--bundle")?, show(p)),
        None => (
            rsmt::model::default_bundle_bytes()
                .ok_or_else(|| {
                    CliError::usage("this build has no embedded model; pass --bundle X.rsmt")
                })?
                .to_vec(),
            format!(
                "embedded {}",
                rsmt::model::default_bundle_source().unwrap_or("?")
            ),
        ),
    };
    let frames = if a.quick { 3 } else { a.frames as usize };
    let reps = if a.quick { 1 } else { 5 };

    // load: parse, graph loading and optimisation, checks and the dry run (bytes in memory).
    let mut load = Vec::new();
    let mut model = None;
    for _ in 0..reps.min(3) {
        let t = a.clock.now();
        let m = Model::from_bytes_with(&bytes, ModelOptions { weights: a.weights })
            .map_err(|e| CliError::usage(format!("{source}: not a usable model bundle: {e}")))?;
        load.push((a.clock.now() - t) * 1e3);
        model = Some(m);
    }
    let model = Arc::new(model.expect("loaded at least once"));
    let load_ms = median(&mut load);
    let m = model.manifest();
    say(format!(
        "bench {} ({source}), load {load_ms:.1} ms; times on the {:?} clock",
        m.name, a.clock
    ));

    // style encoding of a 4 s clip (or the longest the model takes).
    let clip_frames = (4.0 * m.fps).round() as usize;
    let clip_frames = clip_frames.clamp(
        m.style_clip.min_frames as usize,
        m.style_clip.max_frames as usize,
    );
    let clip = style_clip(&model, clip_frames)?;
    let mut enc = Vec::new();
    for _ in 0..reps {
        let t = a.clock.now();
        let s = Style::encode(&model, &clip, m.fps).map_err(fail("style encode"))?;
        enc.push((a.clock.now() - t) * 1e3);
        drop(s);
    }
    let style_encode_ms = median(&mut enc);
    let style_frames = Style::builtin(
        &model,
        m.styles
            .first()
            .ok_or_else(|| CliError::fail("the bundle has no built-in style"))?,
    )
    .map_err(fail("style"))?
    .style_frames();

    let (flops, mut weight_bytes) =
        step_cost(&model, style_frames).map_err(tract_fail("step graph cost"))?;
    // The step reads its compact weights instead of their f32 originals.
    let compact = model.nets().step.compact();
    weight_bytes += compact.packed_bytes as f64 - compact.f32_bytes as f64;
    say(format!(
        "step: {:.2} MFLOP, {:.2} MB of weights per character-step (T' = {style_frames})",
        flops / 1e6,
        weight_bytes / 1e6
    ));

    let mut step = serde_json::Map::new();
    let mut allocs_rsmt = 0u64;
    let mut batch1_us = f64::NAN;
    for batch in BATCHES {
        let t = time_steps(&model, batch, frames, a.clock)?;
        if batch == 1 {
            batch1_us = t.median_us;
        }
        if batch == 64 {
            allocs_rsmt = t.allocs;
        }
        say(format!(
            "batch {batch:>3}: {:9.1} us per character-step (median), p90 {:9.1} us, {} allocations",
            t.median_us, t.p90_us, t.allocs
        ));
        step.insert(
            batch.to_string(),
            json!({
                "rsmt_us_per_char": t.median_us,
                "rsmt_p90_us": t.p90_us,
                "ort_us_per_char": null,
                "ratio_vs_ort": null,
                "gflops": flops / (t.median_us * 1e3),
                "fraction_of_peak": null,
            }),
        );
    }

    // set_target and its deferred plan (target and phase graphs, 8 warm-up steps), which runs
    // inside the next step: that step's time less a steady step's, at batch 1.
    let set_target_us = {
        let start = m.starts.first().expect("checked above");
        let n = m.pose_floats();
        let mut ch =
            Character::new(model.clone(), Start::Builtin(start), 3).map_err(fail("character"))?;
        let (mut target, mut out) = (vec![0f32; n], vec![0f32; n]);
        let mut t = Vec::new();
        for _ in 0..reps.max(3) {
            let t0 = a.clock.now();
            retarget(&mut ch, &mut target, m)?;
            ch.step(&mut out).map_err(fail("step"))?;
            t.push((a.clock.now() - t0) * 1e6 - batch1_us);
        }
        median(&mut t)
    };

    let (replan_ms, steady_ms, prepare_ms) = time_replan(&model, 64, reps.max(4) * 2, a.clock)?;
    say(format!(
        "64 characters re-targeted in one frame: {replan_ms:.2} ms ({:.1} × the steady batch-64 \
         step of {steady_ms:.2} ms); prepare_batch alone {prepare_ms:.2} ms",
        replan_ms / steady_ms
    ));

    let tract_allocs = tract_step_allocs(&model, 64, style_frames).map_err(fail("step graph"))?;
    // The step graph's run is part of every steady step: what is left is rsmt's own.
    let allocs_rsmt_own = allocs_rsmt.saturating_sub(tract_allocs);

    let size = if a.quick { 256 } else { 1024 };
    let tract_gflops =
        tract_matmul_gflops(size, size, size, reps, a.clock).map_err(tract_fail("tract MatMul"))?;
    let bw = bandwidth_gbs(
        if a.quick { 32 << 20 } else { 512 << 20 },
        reps.min(3),
        a.clock,
    );
    say(format!(
        "style encode {style_encode_ms:.2} ms, set_target {set_target_us:.0} us; tract MatMul {size}³ \
         {tract_gflops:.1} GFLOP/s, read bandwidth {bw:.1} GB/s; allocations per step: rsmt \
         {allocs_rsmt_own}, tract {tract_allocs}"
    ));

    let threads = match a.threads {
        None => None,
        Some(max) => {
            let max = max as usize;
            let mut batches = serde_json::Map::new();
            for batch in THREAD_BATCHES {
                let t = time_threads(&model, batch, frames, max)?;
                let cps = |w: usize| t["chars_per_s"][w.to_string()].as_f64().unwrap_or(f64::NAN);
                say(format!(
                    "batch {batch:>3} in {} parts: step_batch {:.0} chars/s; job on 1..{max} workers {}",
                    t["parts"],
                    t["step_batch_chars_per_s"].as_f64().unwrap_or(f64::NAN),
                    (1..=max)
                        .map(|w| format!("{:.0}", cps(w)))
                        .collect::<Vec<_>>()
                        .join(", ")
                ));
                batches.insert(batch.to_string(), t);
            }
            Some(json!({
                "max_workers": max,
                "clock": "wall",
                "batch": Value::Object(batches),
            }))
        }
    };

    let mut bundle = json!({
        "name": m.name,
        "flops_per_step": flops,
        "weight_bytes_per_step": weight_bytes,
    });
    if a.weights != WeightFormat::F32 {
        let f32_model = Arc::new(Model::from_bytes(&bytes).map_err(fail("f32 model"))?);
        let drift = drift_cm(&f32_model, &model)?;
        say(format!(
            "{} weights: joints within {drift:.4} cm of f32's over 40 frames",
            a.weights
        ));
        bundle["weights"] = json!(a.weights.name());
        bundle["drift_cm"] = json!(drift);
    }

    let out = json!({
        "machine": machine(),
        "peak": {
            "openblas_sgemm_gflops": null,
            "tract_matmul_gflops": tract_gflops,
            "bandwidth_gbs": bw,
        },
        "bundle": bundle,
        "step": Value::Object(step),
        "style_encode_ms": style_encode_ms,
        "set_target_us": set_target_us,
        "replan_batch64": {
            "replan_ms": replan_ms,
            "steady_ms": steady_ms,
            "ratio_vs_steady": replan_ms / steady_ms,
            "prepare_ms": prepare_ms,
        },
        "load_ms": load_ms,
        "allocs_per_step": { "rsmt": allocs_rsmt_own, "tract": tract_allocs },
    });
    let mut out = out;
    if let Some(t) = threads {
        out["threads"] = t;
    }
    let text = serde_json::to_string_pretty(&out).expect("JSON of plain values") + "\n";
    std::fs::write(&a.json, text)
        .map_err(|e| CliError::fail(format!("{}: cannot write: {e}", show(&a.json))))?;
    say(format!("wrote {}", show(&a.json)));
    Ok(())
}
