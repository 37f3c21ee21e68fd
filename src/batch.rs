//! Batched stepping (docs/ARCHITECTURE.md §2-3): characters grouped by model, cut into parts,
//! one tract run per part.
//!
//! A group is the characters of one model (the same `Arc<Model>`) whose styles have the same
//! key/value length T' (the step graph's `style_frames` is one size per run; built-in styles
//! usually share it). A group is cut into parts ([`crate::parts`]: from the batch alone, never
//! from the threads), each with an [`Engine`] of its own; [`step_batch`] runs them one after
//! the other, [`crate::job::BatchJob`] on the host's threads, with the same bits. Per part and
//! call: one `target` run and one `phase` run for the characters with a new plan (when any need
//! them), 8 warm-up `step` runs for those, and one `step` run for every character in a
//! transition. Holding characters skip the networks. One-by-one stepping is this same code at
//! batch 1, so the two agree to tract's batch arithmetic (within 1e-5).
//!
//! The `step` runs use two plans of the same graph. Each style with `SHARED_MIN_ROWS` (12) or
//! more rows in the part (5 for the part's only style) runs its rows through
//! [`crate::nets::Nets::step_shared`], in a run of its own whose style caches are one row
//! broadcast over the batch (tract packs its keys and values once per run); the other rows run
//! together through the per-row plan, one cache row each. Every run finishes before any
//! character is committed.
//!
//! The caller keeps a [`BatchScratch`] and passes it to every call: it holds the tract states
//! and input buffers per part, grown on demand and reused, so steady-state calls allocate
//! nothing in rsmt's own code.

use std::sync::{Arc, Weak};

use crate::character::state::{CharacterState, StepFlags, Transition};
use crate::error::{Error, Result};
use crate::features::{CONTEXT, Layout, TtaTable, WARMUP, noise_lambda, scaled_noise};
use crate::model::Model;
use crate::nets::{Graph, GraphState, Sizes, io};
use crate::parts::{PartKey, Parts, Work};
use crate::style::Style;
use sealed::HasState;

/// What [`step_batch`] and [`prepare_batch`] step: a [`crate::character::Character`]. Sealed:
/// the engine works on the character's state, which is not public.
pub trait Batched: HasState {}
impl<T: HasState> Batched for T {}

// A `Batched` bound lets outside code reach these methods, but not use their crate-private
// result.
#[allow(private_interfaces)]
pub(crate) mod sealed {
    use crate::character::state::CharacterState;

    /// The state the engine reads and writes of one character.
    pub trait HasState {
        fn state(&self) -> &CharacterState;
        fn state_mut(&mut self) -> &mut CharacterState;
    }

    impl<T: HasState + ?Sized> HasState for &mut T {
        fn state(&self) -> &CharacterState {
            (**self).state()
        }
        fn state_mut(&mut self) -> &mut CharacterState {
            (**self).state_mut()
        }
    }
}

const STEP_INPUTS: usize = io::step::INPUTS;

/// Row layout of the `step` graph's inputs, written in place into one [`GraphState`]'s input
/// tensors (no copy per run). The style caches are the large inputs (`T' × style` floats per
/// row, four of them per FiLM block): a row's are written only when its style changes, and kept
/// while the run's sizes repeat.
#[derive(Debug)]
struct StepInputs {
    lens: [usize; STEP_INPUTS],
    /// T' the film rows are laid out for, and the style each film row holds.
    style_frames: usize,
    film_rows: Vec<Option<Arc<Style>>>,
    style_width: usize,
    /// For [`crate::nets::Nets::step_shared`]: the film inputs hold one row, every row's style.
    shared: bool,
}

impl StepInputs {
    fn new(layout: &Layout, shared: bool) -> StepInputs {
        let l = layout;
        let mut lens = [0usize; STEP_INPUTS];
        let fixed = [
            l.pos, l.pos, l.rot, l.phase, l.hidden, l.hidden, l.pos, l.rot, l.enc, l.enc, l.style,
            l.noise,
        ];
        lens[..fixed.len()].copy_from_slice(&fixed);
        StepInputs {
            lens,
            style_frames: 0,
            film_rows: Vec::new(),
            style_width: l.style,
            shared,
        }
    }

    /// Shapes `state`'s inputs for `rows` rows of style length `style_frames`; forgets the film
    /// rows when their tensors were replaced.
    fn prepare(&mut self, state: &mut GraphState, rows: usize, style_frames: usize) -> Result<()> {
        if style_frames != self.style_frames {
            self.style_frames = style_frames;
            for k in 0..8 {
                self.lens[io::step::FILM_FIRST + k] = if k % 4 < 2 {
                    self.style_width
                } else {
                    style_frames * self.style_width
                };
            }
            self.film_rows.iter_mut().for_each(|r| *r = None);
        }
        let sizes = Sizes {
            batch: rows,
            frames: 0,
            style_frames,
        };
        if state.prepare(&sizes)? {
            self.film_rows.iter_mut().for_each(|r| *r = None);
        }
        let film_rows = if self.shared { 1 } else { rows };
        if self.film_rows.len() < film_rows {
            self.film_rows.resize(film_rows, None);
        }
        Ok(())
    }

    /// Calls `f` on row `r` of input `i`.
    fn row(
        &self,
        state: &mut GraphState,
        i: usize,
        r: usize,
        f: impl FnOnce(&mut [f32]),
    ) -> Result<()> {
        let len = self.lens[i];
        state.with_input_mut(i, |b| f(&mut b[r * len..(r + 1) * len]))
    }

    /// Writes row `r`: the state (pos, vel, rot) given, the rest from `transition` and the
    /// style.
    #[allow(clippy::too_many_arguments)]
    fn fill(
        &mut self,
        state: &mut GraphState,
        r: usize,
        layout: &Layout,
        transition: &Transition,
        pos: &[f32],
        vel: Vel<'_>,
        rot: &[f32],
        tau: u32,
        style: &Arc<Style>,
        tta: &[TtaTable; 2],
    ) -> Result<()> {
        use io::step::*;
        self.row(state, POS, r, |o| o.copy_from_slice(pos))?;
        match vel {
            Vel::Given(v) => self.row(state, VEL, r, |o| o.copy_from_slice(v))?,
            Vel::Diff(prev) => self.row(state, VEL, r, |o| {
                for ((o, a), b) in o.iter_mut().zip(pos).zip(prev) {
                    *o = a - b;
                }
            })?,
        }
        self.row(state, ROT, r, |o| o.copy_from_slice(rot))?;
        self.row(state, PHASE, r, |o| o.copy_from_slice(&transition.phase))?;
        self.row(state, H, r, |o| o.copy_from_slice(&transition.h))?;
        self.row(state, C, r, |o| o.copy_from_slice(&transition.c))?;
        self.row(state, TARGET_POS, r, |o| {
            o.copy_from_slice(&transition.target_pos)
        })?;
        self.row(state, TARGET_ROT, r, |o| {
            o.copy_from_slice(&transition.target_rot)
        })?;
        self.row(state, TARGET_LATENT, r, |o| {
            o.copy_from_slice(&transition.latent)
        })?;
        self.row(state, TTA_ENC, r, |o| o.copy_from_slice(tta[0].row(tau)))?;
        self.row(state, TTA_STYLE, r, |o| o.copy_from_slice(tta[1].row(tau)))?;
        let lam = noise_lambda(tau, layout.t_zero, layout.t_period);
        self.row(state, NOISE, r, |o| scaled_noise(lam, &transition.eps, o))?;
        let fr = if self.shared { 0 } else { r };
        let same = matches!(&self.film_rows[fr], Some(s) if Arc::ptr_eq(s, style));
        if !same {
            // Forget the row first: a failure half-way leaves it unknown, not stale.
            self.film_rows[fr] = None;
            for (k, c) in style.caches().iter().enumerate() {
                self.row(state, FILM_FIRST + k, fr, |o| o.copy_from_slice(c))?;
            }
            self.film_rows[fr] = Some(style.clone());
        }
        Ok(())
    }
}

enum Vel<'a> {
    Given(&'a [f32]),
    /// `pos − prev`.
    Diff(&'a [f32]),
}

fn check_out(what: &str, v: &[f32]) -> Result<()> {
    match v.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(i) => Err(Error::Inference(format!(
            "{what}[{i}] = {} is not finite",
            v[i]
        ))),
    }
}

/// A `step` plan's run state and its row layout.
#[derive(Debug)]
struct Runner {
    state: GraphState,
    inputs: StepInputs,
}

impl Runner {
    fn new(graph: &Graph, layout: &Layout, shared: bool) -> Result<Runner> {
        Ok(Runner {
            state: graph.spawn()?,
            inputs: StepInputs::new(layout, shared),
        })
    }
}

/// A style shared by at least this many of a run's rows gets the shared-style plan for them,
/// in a run of its own beside the per-row run of the others (when every row shares it, there
/// is no other run). Measured (benches/RESULTS.md, shipped model, T' = 111, batch 64): a
/// shared run of k rows costs about 1.0 ms + 95 µs·k (every weight read once more per run);
/// in the per-row run a row costs about 175 µs. So a run of its own breaks even near 12 rows.
const SHARED_MIN_ROWS: usize = 12;

/// When every row of a run shares one style, the shared-style plan needs this many rows to
/// pay: below it, packing the style's keys and values costs more than reading them in place
/// per row (`examples/plan_crossover.rs`, shipped model: per-row faster at 1-4 rows by 4-15%,
/// shared faster from 5, f32 and f16 weights alike).
const SHARED_ONLY_MIN_ROWS: usize = 5;

/// Splits `from` (character indices, in order) into shared-style groups, one per style with at
/// least [`SHARED_MIN_ROWS`] rows (or [`SHARED_ONLY_MIN_ROWS`] for the only style), written to
/// `shared[..g]`, and the per-row rest; returns `g`. `style_key(i)` identifies character `i`'s
/// style. Groups come in the order of their styles' first rows, and every list keeps `from`'s
/// order. No groups unless `have_shared`. `styles` is scratch.
fn split_rows(
    style_key: impl Fn(usize) -> usize,
    from: &[usize],
    have_shared: bool,
    styles: &mut Vec<(usize, usize)>,
    per_row: &mut Vec<usize>,
    shared: &mut Vec<Vec<usize>>,
) -> usize {
    per_row.clear();
    styles.clear();
    if have_shared {
        for &i in from {
            let k = style_key(i);
            match styles.iter_mut().find(|(s, _)| *s == k) {
                Some(e) => e.1 += 1,
                None => styles.push((k, 1)),
            }
        }
    }
    // Each style's count becomes its group number (from 1), or 0 for the per-row run.
    let only_one = styles.len() == 1;
    let mut groups = 0;
    for e in styles.iter_mut() {
        let min = if only_one {
            SHARED_ONLY_MIN_ROWS
        } else {
            SHARED_MIN_ROWS
        };
        e.1 = if e.1 >= min {
            groups += 1;
            groups
        } else {
            0
        };
    }
    if shared.len() < groups {
        shared.resize_with(groups, Vec::new);
    }
    shared[..groups].iter_mut().for_each(Vec::clear);
    for &i in from {
        let k = style_key(i);
        match styles.iter().find(|(s, _)| *s == k) {
            Some(&(_, g)) if g > 0 => shared[g - 1].push(i),
            _ => per_row.push(i),
        }
    }
    groups
}

/// The style of a character with one (every character the engine steps has one).
fn style_of<C: HasState>(ch: &C) -> &Arc<Style> {
    ch.state().style.as_ref().expect("checked")
}

/// [`split_rows`] by style, then grows `runners` to one shared-plan state per group; returns
/// the number of groups.
fn split_runs<C: HasState>(
    chars: &[C],
    from: &[usize],
    shared_plan: Option<&Graph>,
    styles: &mut Vec<(usize, usize)>,
    per_row: &mut Vec<usize>,
    shared_rows: &mut Vec<Vec<usize>>,
    runners: &mut Vec<Runner>,
) -> Result<usize> {
    let groups = split_rows(
        |i| Arc::as_ptr(style_of(&chars[i])) as usize,
        from,
        shared_plan.is_some(),
        styles,
        per_row,
        shared_rows,
    );
    if groups > 0 {
        let layout = chars[shared_rows[0][0]].state().layout();
        ensure_shared_runners(runners, groups, shared_plan, layout)?;
    }
    Ok(groups)
}

/// Grows `runners` to `n` states of the shared-style plan.
fn ensure_shared_runners(
    runners: &mut Vec<Runner>,
    n: usize,
    graph: Option<&Graph>,
    layout: &Layout,
) -> Result<()> {
    while runners.len() < n {
        let g = graph.ok_or_else(|| {
            Error::Inference("the model has no shared-style step plan".to_string())
        })?;
        runners.push(Runner::new(g, layout, true)?);
    }
    Ok(())
}

/// Tract states and buffers for stepping characters of one model.
#[derive(Debug)]
pub(crate) struct Engine {
    model: Weak<Model>,
    /// The per-row `step` plan's state, and states of the shared-style plan where the model
    /// has it (one per style group, grown on demand).
    step: Runner,
    shared_plan: Option<Graph>,
    shared: Vec<Runner>,
    /// Separate states for warm-up runs (batches of another size), or `None` to share the
    /// stepping ones.
    warm: Option<(Runner, Vec<Runner>)>,
    target: GraphState,
    phase: GraphState,
    target_in: Vec<f32>,
    phase_in: Vec<f32>,
    pend: Vec<usize>,
    need_phase: Vec<usize>,
    /// Characters in a transition this call, and their split into runs: the per-row run's
    /// rows, and `groups` shared-style runs' (see [`split_rows`]).
    active: Vec<usize>,
    rows: Vec<usize>,
    shared_rows: Vec<Vec<usize>>,
    groups: usize,
    styles: Vec<(usize, usize)>,
    state_len: usize,
    phase_len: usize,
}

impl Engine {
    /// Whether the engine's model is still alive (engines of dropped models are freed).
    pub(crate) fn is_live(&self) -> bool {
        self.model.strong_count() > 0
    }

    pub(crate) fn new(model: &Arc<Model>, rows: usize, separate_warmup: bool) -> Result<Engine> {
        let (nets, layout) = (model.nets(), model.layout());
        let phase_len = crate::bundle::PHASE_CONTEXT_STEPS * layout.pae;
        let runners = || -> Result<(Runner, Vec<Runner>)> {
            let mut shared = Vec::new();
            let n = usize::from(nets.step_shared.is_some());
            ensure_shared_runners(&mut shared, n, nets.step_shared.as_ref(), layout)?;
            Ok((Runner::new(&nets.step, layout, false)?, shared))
        };
        let (step, shared) = runners()?;
        Ok(Engine {
            model: Arc::downgrade(model),
            step,
            shared_plan: nets.step_shared.clone(),
            shared,
            warm: if separate_warmup {
                Some(runners()?)
            } else {
                None
            },
            target: nets.target.spawn()?,
            phase: nets.phase.spawn()?,
            target_in: vec![0.0; rows * layout.state],
            phase_in: vec![0.0; rows * phase_len],
            pend: Vec::with_capacity(rows),
            need_phase: Vec::with_capacity(rows),
            active: Vec::with_capacity(rows),
            rows: Vec::with_capacity(rows),
            shared_rows: vec![Vec::with_capacity(rows)],
            groups: 0,
            styles: Vec::new(),
            state_len: layout.state,
            phase_len,
        })
    }

    /// Steps `chars[idx]` (all of this engine's model, all with a style of one T'), writing
    /// pose `i` at `outs[i·stride..]` and its flags at `flags[i]`. On error every character of
    /// this call is as it was before it: plans this call resolved go back to pending.
    pub(crate) fn step_group<C: HasState>(
        &mut self,
        chars: &mut [C],
        idx: &[usize],
        outs: &mut [f32],
        stride: usize,
        flags: &mut [StepFlags],
    ) -> Result<()> {
        let Some(style_frames) = self.resolve_pending(chars, idx)? else {
            return Ok(());
        };

        self.active.clear();
        self.active.extend(
            idx.iter()
                .copied()
                .filter(|&i| chars[i].state().transition.active),
        );
        // Both runs first, then the commits: a failed run leaves every character as it was.
        if let Err(e) = self.run_steps(chars, style_frames) {
            for &i in &self.pend {
                chars[i].state_mut().uncommit_plan();
            }
            return Err(e);
        }
        let shared = self.shared.iter().zip(&self.shared_rows).take(self.groups);
        for (Runner { state, inputs }, rows) in
            std::iter::once((&self.step, &self.rows)).chain(shared)
        {
            use io::step::*;
            let lens = [
                inputs.lens[POS],
                inputs.lens[VEL],
                inputs.lens[ROT],
                inputs.lens[PHASE],
                inputs.lens[H],
                inputs.lens[C],
            ];
            for (r, &i) in rows.iter().enumerate() {
                let mut out: [&[f32]; 6] = [&[]; 6];
                for (k, o) in [POS_NEXT, VEL_NEXT, ROT_NEXT, PHASE_NEXT, H_NEXT, C_NEXT]
                    .into_iter()
                    .enumerate()
                {
                    out[k] = &state.output(o)?[r * lens[k]..(r + 1) * lens[k]];
                }
                let pose_out = &mut outs[i * stride..i * stride + stride];
                flags[i] = chars[i].state_mut().commit_step(out, pose_out);
            }
        }
        // `active` is the in-order subsequence of `idx` that stepped; the rest hold.
        let mut ai = 0;
        for &i in idx {
            let ch = chars[i].state_mut();
            if ai < self.active.len() && self.active[ai] == i {
                ai += 1;
            } else {
                flags[i] = ch.hold(&mut outs[i * stride..i * stride + stride]);
            }
            ch.finish_step(flags[i], &outs[i * stride..i * stride + stride]);
        }
        Ok(())
    }

    /// The step runs of `self.active`, split between the plans; their outputs stay in the
    /// runners' states.
    fn run_steps<C: HasState>(&mut self, chars: &mut [C], style_frames: usize) -> Result<()> {
        self.groups = 0;
        let groups = split_runs(
            chars,
            &self.active,
            self.shared_plan.as_ref(),
            &mut self.styles,
            &mut self.rows,
            &mut self.shared_rows,
            &mut self.shared,
        )?;
        self.groups = groups;
        let shared = self.shared.iter_mut().zip(&self.shared_rows).take(groups);
        for (Runner { state, inputs }, rows) in
            std::iter::once((&mut self.step, &self.rows)).chain(shared)
        {
            if rows.is_empty() {
                continue;
            }
            inputs.prepare(state, rows.len(), style_frames)?;
            for (r, &i) in rows.iter().enumerate() {
                let ch = chars[i].state();
                let transition = &ch.transition;
                inputs.fill(
                    state,
                    r,
                    ch.layout(),
                    transition,
                    &transition.pos,
                    Vel::Given(&transition.vel),
                    &transition.rot,
                    transition.len - transition.k,
                    style_of(&chars[i]),
                    ch.model.tta_tables(),
                )?;
            }
            state.run_prepared()?;
            use io::step::*;
            for o in [POS_NEXT, VEL_NEXT, ROT_NEXT, PHASE_NEXT, H_NEXT, C_NEXT] {
                check_out("step graph output", state.output(o)?)?;
            }
        }
        Ok(())
    }

    /// Resolves the pending plans among `chars[idx]` (one style T'); returns that T', or `None`
    /// for an empty `idx`.
    pub(crate) fn resolve_pending<C: HasState>(
        &mut self,
        chars: &mut [C],
        idx: &[usize],
    ) -> Result<Option<usize>> {
        let Some(first) = idx.first() else {
            return Ok(None);
        };
        let style_frames = match &chars[*first].state().style {
            Some(s) => s.style_frames(),
            None => return Err(Error::InvalidArgument("the character has no style".into())),
        };
        self.pend.clear();
        self.pend.extend(
            idx.iter()
                .copied()
                .filter(|&i| chars[i].state().plan.active),
        );
        if !self.pend.is_empty() {
            self.resolve(chars, style_frames)?;
        }
        Ok(Some(style_frames))
    }

    /// Turns the plans of `self.pend` into transitions: target latents, initial phases, warm-up.
    fn resolve<C: HasState>(&mut self, chars: &mut [C], style_frames: usize) -> Result<()> {
        let pending = self.pend.len();
        let (state_len, phase_len) = (self.state_len, self.phase_len);
        if self.target_in.len() < pending * state_len {
            self.target_in.resize(pending * state_len, 0.0);
        }
        self.need_phase.clear();
        for r in 0..pending {
            let row = &mut self.target_in[r * state_len..(r + 1) * state_len];
            if chars[self.pend[r]].state_mut().prepare_plan(row) {
                self.need_phase.push(r);
            }
        }
        self.target.run(
            &Sizes::batch(pending),
            &[&self.target_in[..pending * state_len]],
        )?;
        let latents = self.target.output(io::target::TARGET_LATENT)?;
        check_out("target graph output", latents)?;
        for r in 0..pending {
            let next = &mut chars[self.pend[r]].state_mut().scratch.next;
            let e = next.latent.len();
            next.latent.copy_from_slice(&latents[r * e..(r + 1) * e]);
        }
        let phase_rows = self.need_phase.len();
        if phase_rows > 0 {
            if self.phase_in.len() < phase_rows * phase_len {
                self.phase_in.resize(phase_rows * phase_len, 0.0);
            }
            for q in 0..phase_rows {
                chars[self.pend[self.need_phase[q]]]
                    .state()
                    .write_phase_context(&mut self.phase_in[q * phase_len..(q + 1) * phase_len]);
            }
            self.phase.run(
                &Sizes::batch(phase_rows),
                &[&self.phase_in[..phase_rows * phase_len]],
            )?;
            let phases = self.phase.output(io::phase::PHASE)?;
            check_out("phase graph output", phases)?;
            for q in 0..phase_rows {
                let next = &mut chars[self.pend[self.need_phase[q]]]
                    .state_mut()
                    .scratch
                    .next;
                let e = next.phase.len();
                next.phase.copy_from_slice(&phases[q * e..(q + 1) * e]);
            }
        }
        // Warm-up over context frames 1..=8 with τ = L + 9 − t, keeping only h and c; split
        // between the plans as the steps are.
        let (step, shared) = match self.warm.as_mut() {
            Some((a, b)) => (a, b),
            None => (&mut self.step, &mut self.shared),
        };
        let groups = split_runs(
            chars,
            &self.pend,
            self.shared_plan.as_ref(),
            &mut self.styles,
            &mut self.rows,
            &mut self.shared_rows,
            shared,
        )?;
        for t in 1..=WARMUP {
            let shared_runs = shared.iter_mut().zip(&self.shared_rows).take(groups);
            for (Runner { state, inputs }, rows) in
                std::iter::once((&mut *step, &self.rows)).chain(shared_runs)
            {
                if rows.is_empty() {
                    continue;
                }
                inputs.prepare(state, rows.len(), style_frames)?;
                for (q, &i) in rows.iter().enumerate() {
                    let ch = chars[i].state();
                    let (layout, scratch) = (ch.layout(), &ch.scratch);
                    let tau = scratch.next.len + (CONTEXT as u32 - 1) - t as u32;
                    let pos = &scratch.p[t * layout.pos..(t + 1) * layout.pos];
                    let prev = &scratch.p[(t - 1) * layout.pos..t * layout.pos];
                    let rot = &scratch.r6[t * layout.rot..(t + 1) * layout.rot];
                    inputs.fill(
                        state,
                        q,
                        layout,
                        &scratch.next,
                        pos,
                        Vel::Diff(prev),
                        rot,
                        tau,
                        style_of(&chars[i]),
                        ch.model.tta_tables(),
                    )?;
                }
                state.run_prepared()?;
                let (h, c) = (
                    state.output(io::step::H_NEXT)?,
                    state.output(io::step::C_NEXT)?,
                );
                check_out("step graph output (warm-up)", h)?;
                check_out("step graph output (warm-up)", c)?;
                for (q, &i) in rows.iter().enumerate() {
                    let next = &mut chars[i].state_mut().scratch.next;
                    let e = next.h.len();
                    next.h.copy_from_slice(&h[q * e..(q + 1) * e]);
                    next.c.copy_from_slice(&c[q * e..(q + 1) * e]);
                }
            }
        }
        for r in 0..pending {
            chars[self.pend[r]].state_mut().commit_plan();
        }
        Ok(())
    }
}

/// Reusable state of [`step_batch`], [`prepare_batch`] and
/// [`crate::clock::advance_batch`]: tract states and buffers per part of a batch
/// ([`crate::parts`]), and the cut's buffers. Keep one per thread that steps batches and pass it
/// to every call. Engines of dropped models are freed at the next call.
#[derive(Debug, Default)]
pub struct BatchScratch {
    engines: Vec<(PartKey, Engine)>,
    pub(crate) parts: Parts,
}

impl BatchScratch {
    pub fn new() -> BatchScratch {
        BatchScratch::default()
    }

    /// Frees the engines of models that are gone ([`step_batch`] also does at each call).
    pub fn release_dead(&mut self) {
        self.engines.retain(|(_, e)| e.is_live());
    }

    /// The engine of part `key` of `model` (made on first use, sized for `rows`).
    pub(crate) fn engine(
        &mut self,
        model: &Arc<Model>,
        key: PartKey,
        rows: usize,
    ) -> Result<&mut Engine> {
        let at = match self.engines.iter().position(|(k, _)| *k == key) {
            Some(p) => p,
            None => {
                self.engines.push((key, Engine::new(model, rows, true)?));
                self.engines.len() - 1
            }
        };
        Ok(&mut self.engines[at].1)
    }
}

/// The cut's view of a character with a style: its group, style and work.
pub(crate) fn part_info(state: &CharacterState, work: Work) -> crate::parts::Info {
    let style = state.style.as_ref()?;
    Some((
        (Arc::as_ptr(&state.model) as usize, style.style_frames()),
        Arc::as_ptr(style) as usize,
        work,
    ))
}

/// Steps every character one model frame, as [`crate::character::Character::step`] would one by
/// one: pose `i` (`10 + 4·J` floats of its model) goes to `outs[i·stride..]`, its flags to
/// `flags[i]`. `stride` must fit the largest pose; `outs` holds `characters.len() · stride`
/// floats. Sizes and styles are checked before anything runs. The batch runs in parts
/// ([`crate::parts`]), one after the other; [`crate::job::BatchJob`] runs the same parts on
/// other threads and gives the same bits. When a part's run fails, its characters are not
/// advanced (flags 0), the others are, and the call returns [`Error::Partial`].
pub fn step_batch<C: Batched>(
    scratch: &mut BatchScratch,
    characters: &mut [&mut C],
    outs: &mut [f32],
    stride: usize,
    flags: &mut [StepFlags],
) -> Result<()> {
    check_batch(characters, outs.len(), stride, flags.len())?;
    // A part that does not run (its engine could not be made) keeps flags 0.
    flags.fill(StepFlags::NONE);
    for_each_part(
        scratch,
        characters,
        |_, s| Work::of_step(s),
        "stepped",
        |engine, chars, part| {
            let r = engine.step_group(chars, part, outs, stride, flags);
            if r.is_err() {
                for &i in part {
                    flags[i] = StepFlags::NONE;
                }
            }
            r
        },
    )
}

/// The argument checks of [`step_batch`], given its outputs' lengths: `flags` and `outs` sized
/// for the characters, `stride` fitting every pose, every character with a style.
pub(crate) fn check_batch<C: HasState>(
    characters: &[C],
    outs: usize,
    stride: usize,
    flags: usize,
) -> Result<()> {
    let n = characters.len();
    if flags != n {
        return Err(Error::WrongSize(format!(
            "{flags} flags for {n} characters"
        )));
    }
    if outs != n * stride {
        return Err(Error::WrongSize(format!(
            "{outs} output floats for {n} characters × stride {stride}"
        )));
    }
    for (i, ch) in characters.iter().enumerate() {
        let state = ch.state();
        let pose_floats = state.layout().pose;
        if stride < pose_floats {
            return Err(Error::WrongSize(format!(
                "stride {stride} < character {i}'s pose of {pose_floats} floats"
            )));
        }
        if state.style.is_none() {
            return Err(Error::InvalidArgument(format!(
                "character {i} has no style"
            )));
        }
    }
    Ok(())
}

/// Does the work of every pending target among `characters` now, batched as [`step_batch`]
/// would (in its parts: one `target` and one `phase` run per part, warm-up batched), so that
/// their next step costs a steady step ([`crate::character::Character::prepare`] for many) and
/// gives the bits [`step_batch`] alone would have. Characters without a pending target, or
/// without a style, are left alone. When a part's runs fail its targets stay pending, the other
/// parts' are prepared, and the call returns [`Error::Partial`] (or the error when every part
/// failed).
pub fn prepare_batch<C: Batched>(
    scratch: &mut BatchScratch,
    characters: &mut [&mut C],
) -> Result<()> {
    for_each_part(
        scratch,
        characters,
        |_, s| Work::of_step(s),
        "prepared",
        |engine, chars, part| engine.resolve_pending(chars, part).map(|_| ()),
    )
}

/// Cuts `characters` (those with a style) into parts by `work` (of each character's index and
/// state) and runs `f` on each part with
/// its engine; collects the failures as [`step_batch`] documents. Parts without a starting or
/// steady character are run too (`f` holds or skips them).
pub(crate) fn for_each_part<C: HasState>(
    scratch: &mut BatchScratch,
    characters: &mut [C],
    work: impl Fn(usize, &CharacterState) -> Work,
    done: &str,
    mut f: impl FnMut(&mut Engine, &mut [C], &[usize]) -> Result<()>,
) -> Result<()> {
    scratch.release_dead();
    let mut parts = std::mem::take(&mut scratch.parts);
    parts.plan(characters.len(), |i| {
        let s = characters[i].state();
        part_info(s, work(i, s))
    });
    let (mut failed, mut total) = (0usize, 0usize);
    let mut first_err: Option<Error> = None;
    for p in &parts.parts {
        let idx = &parts.order[p.start..p.end];
        let model = characters[idx[0]].state().model.clone();
        let r = scratch
            .engine(&model, p.key, idx.len())
            .and_then(|engine| f(engine, characters, idx));
        if let Err(e) = r {
            failed += idx.len();
            first_err.get_or_insert(e);
        }
        total += idx.len();
    }
    scratch.parts = parts;
    match first_err {
        None => Ok(()),
        Some(e) if failed == total => Err(e),
        Some(e) => Err(Error::Partial(format!(
            "{failed} of {total} characters were not {done}: {e}"
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::model::test_fixture as model;

    #[test]
    fn the_model_has_a_shared_style_step_plan() {
        assert!(model().nets().step_shared.is_some());
    }

    /// Four styles: 14, 12, 3 and 2 rows. With all of them the first two get a shared-style
    /// run each and the others the per-row run; fewer rows of a style than the threshold stay
    /// per-row, and an only style needs fewer.
    #[test]
    fn rows_split_into_shared_style_runs_by_style_count() {
        let style = |c: usize| match c {
            0..14 => 0,
            14..26 => 1,
            26..29 => 2,
            _ => 3,
        };
        let all: Vec<usize> = (0..31).collect();
        let (mut styles, mut per_row, mut shared) = (Vec::new(), Vec::new(), Vec::new());
        let mut split = |from: &[usize]| {
            let g = split_rows(style, from, true, &mut styles, &mut per_row, &mut shared);
            (shared[..g].to_vec(), per_row.clone())
        };
        let range = |a: usize, b: usize| (a..b).collect::<Vec<_>>();
        assert_eq!(
            split(&all),
            (vec![range(0, 14), range(14, 26)], range(26, 31))
        );
        let (groups, rest) = split(&all[4..]);
        assert_eq!(groups, vec![range(14, 26)]);
        assert_eq!(
            rest,
            (4..14).chain(26..31).collect::<Vec<_>>(),
            "10 rows of a style are too few for a run of their own"
        );
        assert_eq!(
            split(&all[26..29]),
            (vec![], range(26, 29)),
            "one style, 3 rows: per-row"
        );
        assert_eq!(
            split(&all[14..19]),
            (vec![range(14, 19)], vec![]),
            "one style, 5 rows: shared"
        );
        let g = split_rows(style, &all, false, &mut styles, &mut per_row, &mut shared);
        assert_eq!((g, per_row), (0, all), "no shared plan: every row per-row");
    }
}
