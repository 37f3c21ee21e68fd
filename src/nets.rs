//! The bundle's ONNX graphs in tract (docs/bundle.md §4).
//!
//! A [`Graph`] is loaded and optimised once, with its symbolic dimensions (`batch`, and `frames`
//! for the style clip) left symbolic, so one plan serves every batch size. It is immutable and
//! shared (cheap to clone). Each user spawns a [`GraphState`], which owns tract's per-run state
//! and reuses its input tensors between runs.
//!
//! Inputs and outputs are addressed in the **canonical order** of docs/bundle.md §4 (the
//! constants in [`io`]), whatever order the ONNX file declares them in; the graph binds by name.
//! All data is f32, C order, batch-major.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;

use tract_onnx::prelude::*;

use crate::bundle::{Bundle, Dim, GraphDesc, Manifest, STYLE_OUTPUTS, shape_string};
use crate::error::{Error, Result, panic_message};

mod compact;
mod ops;
pub use compact::{CompactReport, WeightFormat, WeightStore};
pub use ops::onnx;

/// Canonical input/output indices of each graph (docs/bundle.md §4 table order).
pub mod io {
    /// `style`: clip → style caches.
    pub mod style {
        pub const CLIP: usize = 0;
        // Outputs: bundle::STYLE_OUTPUTS order.
        pub const FILM1_GAMMA: usize = 0;
        pub const FILM1_BETA: usize = 1;
        pub const FILM1_KEYS: usize = 2;
        pub const FILM1_VALUES: usize = 3;
        pub const FILM2_GAMMA: usize = 4;
        pub const FILM2_BETA: usize = 5;
        pub const FILM2_KEYS: usize = 6;
        pub const FILM2_VALUES: usize = 7;
    }
    /// `target`: target features → target latent.
    pub mod target {
        pub const TARGET: usize = 0;
        pub const TARGET_LATENT: usize = 0;
    }
    /// `step`: one model frame.
    pub mod step {
        pub const POS: usize = 0;
        pub const VEL: usize = 1;
        pub const ROT: usize = 2;
        pub const PHASE: usize = 3;
        pub const H: usize = 4;
        pub const C: usize = 5;
        pub const TARGET_POS: usize = 6;
        pub const TARGET_ROT: usize = 7;
        pub const TARGET_LATENT: usize = 8;
        pub const TTA_ENC: usize = 9;
        pub const TTA_STYLE: usize = 10;
        pub const NOISE: usize = 11;
        /// The eight style caches follow, in bundle::STYLE_OUTPUTS order.
        pub const FILM_FIRST: usize = 12;
        pub const INPUTS: usize = 20;
        // Outputs.
        pub const POS_NEXT: usize = 0;
        pub const VEL_NEXT: usize = 1;
        pub const ROT_NEXT: usize = 2;
        pub const PHASE_NEXT: usize = 3;
        pub const H_NEXT: usize = 4;
        pub const C_NEXT: usize = 5;
    }
    /// `phase`: causal initial phase.
    pub mod phase {
        pub const CONTEXT: usize = 0;
        pub const PHASE: usize = 0;
    }
    /// `pae`: phase autoencoder encoder.
    pub mod pae {
        pub const WINDOW: usize = 0;
        pub const PHASE: usize = 0;
        pub const AMPLITUDE: usize = 1;
        pub const FREQUENCY: usize = 2;
    }
}

/// Values of the symbolic dimensions for one run. Unused ones may stay 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Sizes {
    /// Batch size n ≥ 1.
    pub batch: usize,
    /// `style` only: columns of the clip (`poses − 1`).
    pub frames: usize,
    /// `step` only: T' of the film keys/values.
    pub style_frames: usize,
}

impl Sizes {
    pub fn batch(n: usize) -> Sizes {
        Sizes {
            batch: n,
            ..Sizes::default()
        }
    }
    fn resolve(&self, d: &Dim) -> Result<usize> {
        match d {
            Dim::Fixed(n) => Ok(*n as usize),
            Dim::Symbol(s) => {
                let v = match s.as_str() {
                    "batch" => self.batch,
                    "frames" => self.frames,
                    "style_frames" => self.style_frames,
                    _ => 0,
                };
                if v == 0 {
                    Err(Error::InvalidArgument(format!(
                        "the size of `{s}` must be at least 1"
                    )))
                } else {
                    Ok(v)
                }
            }
        }
    }
}

type Plan = TypedSimplePlan;
type State = TypedSimpleState;

#[derive(Debug)]
struct GraphInner {
    name: String,
    plan: Arc<Plan>,
    /// Canonical declarations (docs order, manifest shapes).
    inputs: Vec<crate::bundle::TensorDesc>,
    outputs: Vec<crate::bundle::TensorDesc>,
    /// canonical index → ONNX index
    input_to_onnx: Vec<usize>,
    output_to_onnx: Vec<usize>,
    /// The products [`compact::use_compact_weights`] replaced.
    compact: CompactReport,
}

/// One optimised graph, shared and immutable. `Clone` is an `Arc` clone.
#[derive(Debug, Clone)]
pub struct Graph {
    inner: Arc<GraphInner>,
}

fn tract_err(graph: &str, stage: &str, e: impl std::fmt::Display) -> Error {
    Error::BundleFormat(format!("graph `{graph}`: {stage}: {e:#}"))
}

impl Graph {
    /// Loads ONNX `bytes`, checks its I/O against `declared` (the manifest's entry, ONNX order)
    /// and `canonical` (the doc's I/O, `Manifest::expected_graph`), and optimises it.
    pub fn from_onnx(
        name: &str,
        bytes: &[u8],
        declared: &GraphDesc,
        canonical: &GraphDesc,
    ) -> Result<Graph> {
        let f32_weights = WeightStore::new(WeightFormat::F32);
        Self::from_onnx_broadcast(name, bytes, declared, canonical, &[], &f32_weights)
    }

    /// [`Graph::from_onnx`] with the inputs named in `broadcast` taken at batch 1 (their leading
    /// `batch` axis fixed to 1), broadcast over the other inputs' batch by the graph's own ops.
    /// Fails where the graph cannot broadcast them (a reshape that names the batch, say).
    /// `weights`: how its weight matrices are held, shared with the model's other graphs.
    pub fn from_onnx_broadcast(
        name: &str,
        bytes: &[u8],
        declared: &GraphDesc,
        canonical: &GraphDesc,
        broadcast: &[&str],
        weights: &WeightStore,
    ) -> Result<Graph> {
        // tract may panic on malformed protobufs (it indexes by name); keep that inside.
        let r = catch_unwind(AssertUnwindSafe(|| {
            Self::load(name, bytes, declared, canonical, broadcast, weights)
        }));
        match r {
            Ok(r) => r,
            Err(p) => Err(Error::BundleFormat(format!(
                "graph `{name}`: tract panicked while loading: {}",
                panic_message(&*p)
            ))),
        }
    }

    fn load(
        name: &str,
        bytes: &[u8],
        declared: &GraphDesc,
        canonical: &GraphDesc,
        broadcast: &[&str],
        weights: &WeightStore,
    ) -> Result<Graph> {
        // Output and intermediate shapes are inferred by tract rather than read from
        // value-info: dynamo exports name derived dims (`frames - 8`) in ways tract cannot
        // always unify, the value-info names the batch of every tensor (which
        // broadcast inputs break), and the analysis is faster without it.
        let mut model = onnx()
            .with_ignore_output_shapes(true)
            .with_ignore_value_info(true)
            .model_for_read(&mut &bytes[..])
            .map_err(|e| tract_err(name, "not a loadable ONNX model", e))?;
        // Without these bounds tract cannot prove `batch · 256 > 32`, and keeps element-wise
        // ops on `batch`-sized tensors in their generic, allocating form.
        for a in ["batch >= 1", "frames >= 1", "style_frames >= 1"] {
            model
                .symbols
                .add_assertion(a)
                .map_err(|e| tract_err(name, "symbols", e))?;
        }
        let one_row = |list: &[crate::bundle::TensorDesc]| -> Vec<crate::bundle::TensorDesc> {
            list.iter()
                .map(|t| {
                    let mut t = t.clone();
                    if broadcast.contains(&t.name.as_str()) && !t.shape.is_empty() {
                        t.shape[0] = Dim::Fixed(1);
                    }
                    t
                })
                .collect()
        };
        let declared = GraphDesc {
            inputs: one_row(&declared.inputs),
            ..declared.clone()
        };
        let canonical = GraphDesc {
            inputs: one_row(&canonical.inputs),
            ..canonical.clone()
        };
        if !broadcast.is_empty() {
            if model.inputs.len() != declared.inputs.len() {
                return Err(Error::BundleContract(format!(
                    "graph `{name}`: the ONNX model has {} inputs, the manifest lists {}",
                    model.inputs.len(),
                    declared.inputs.len()
                )));
            }
            for (i, d) in declared.inputs.iter().enumerate() {
                let dims: TVec<TDim> = d
                    .shape
                    .iter()
                    .map(|x| match x {
                        Dim::Fixed(n) => TDim::Val(*n as i64),
                        Dim::Symbol(s) => TDim::Sym(model.symbols.sym(s)),
                    })
                    .collect();
                model
                    .set_input_fact(i, InferenceFact::dt_shape(f32::datum_type(), dims))
                    .map_err(|e| tract_err(name, "setting input facts", e))?;
            }
        }
        let typed = model
            .into_typed()
            .map_err(|e| tract_err(name, "type and shape analysis", e))?;
        check_onnx_io(name, &typed, &declared)?;
        let mut optimized = typed;
        declutter(&mut optimized).map_err(|e| tract_err(name, "decluttering", e))?;
        ops::use_row_products(&mut optimized).map_err(|e| tract_err(name, "row products", e))?;
        let compact = compact::use_compact_weights(&mut optimized, weights)
            .map_err(|e| tract_err(name, "compact weights", e))?;
        ops::use_expert_blends(&mut optimized).map_err(|e| tract_err(name, "expert blends", e))?;
        ops::use_narrow_binaries(&mut optimized)
            .map_err(|e| tract_err(name, "narrow binary ops", e))?;
        optimized
            .optimize()
            .map_err(|e| tract_err(name, "optimisation", e))?;
        let plan = optimized
            .into_runnable()
            .map_err(|e| tract_err(name, "planning", e))?;

        let index = |side: &str, list: &[crate::bundle::TensorDesc], want: &str| -> Result<usize> {
            list.iter().position(|t| t.name == want).ok_or_else(|| {
                Error::BundleContract(format!("graph `{name}` declares no {side} `{want}`"))
            })
        };
        let input_to_onnx = canonical
            .inputs
            .iter()
            .map(|t| index("input", &declared.inputs, &t.name))
            .collect::<Result<Vec<_>>>()?;
        let output_to_onnx = canonical
            .outputs
            .iter()
            .map(|t| index("output", &declared.outputs, &t.name))
            .collect::<Result<Vec<_>>>()?;
        Ok(Graph {
            inner: Arc::new(GraphInner {
                name: name.to_string(),
                plan,
                inputs: canonical.inputs.clone(),
                outputs: canonical.outputs.clone(),
                input_to_onnx,
                output_to_onnx,
                compact,
            }),
        })
    }

    pub fn name(&self) -> &str {
        &self.inner.name
    }

    /// The weight matrices this graph holds in a compact format (none for f32).
    pub fn compact(&self) -> CompactReport {
        self.inner.compact
    }
    /// Inputs in canonical order (names and manifest shapes).
    pub fn inputs(&self) -> &[crate::bundle::TensorDesc] {
        &self.inner.inputs
    }
    /// Outputs in canonical order.
    pub fn outputs(&self) -> &[crate::bundle::TensorDesc] {
        &self.inner.outputs
    }
    pub fn input_index(&self, name: &str) -> Option<usize> {
        self.inner.inputs.iter().position(|t| t.name == name)
    }
    pub fn output_index(&self, name: &str) -> Option<usize> {
        self.inner.outputs.iter().position(|t| t.name == name)
    }
    /// Floats of canonical input `i` for the given sizes.
    pub fn input_len(&self, i: usize, sizes: &Sizes) -> Result<usize> {
        desc_len(self.inner.inputs.get(i), sizes, "input")
    }
    /// Floats of canonical output `i` for the given sizes; `style_frames` must be set for the
    /// style graph's keys/values.
    pub fn output_len(&self, i: usize, sizes: &Sizes) -> Result<usize> {
        desc_len(self.inner.outputs.get(i), sizes, "output")
    }

    /// A fresh per-user run state.
    pub fn spawn(&self) -> Result<GraphState> {
        let state = self.inner.plan.spawn().map_err(|e| {
            Error::Inference(format!("graph `{}`: spawning a state: {e:#}", self.name()))
        })?;
        Ok(GraphState {
            graph: self.clone(),
            state,
            inputs: vec![None; self.inner.inputs.len()],
            prepared: None,
            has_outputs: false,
        })
    }
}

/// tract's declutter passes that split one matrix product into several: `ConcatThenEinsum`
/// turns a product of a concatenation into one product per part plus adds, `PushSliceUp` a
/// product whose output is sliced (the LSTM's four gates) into one product per slice. Our
/// graphs concatenate their inputs before dense layers, so both made many small products and
/// full-width adds: without them the step is 24% faster at batch 64 and 7% at batch 1
/// (benches/RESULTS.md).
const SKIPPED_DECLUTTER_PASSES: [&str; 2] = ["ConcatThenEinsum", "PushSliceUp"];

fn is_skipped_pass(pass: &dyn tract_onnx::tract_core::optim::TypedPass) -> bool {
    let name = format!("{pass:?}");
    SKIPPED_DECLUTTER_PASSES.iter().any(|s| name.starts_with(s))
}

/// `TypedModel::declutter` less [`SKIPPED_DECLUTTER_PASSES`].
fn declutter(model: &mut TypedModel) -> TractResult<()> {
    let mut optimizer = tract_onnx::tract_core::optim::Optimizer::declutter();
    optimizer.passes.retain(|p| !is_skipped_pass(p.as_ref()));
    optimizer.optimize(model)
}

fn desc_len(d: Option<&crate::bundle::TensorDesc>, sizes: &Sizes, side: &str) -> Result<usize> {
    let d = d.ok_or_else(|| Error::InvalidArgument(format!("no such {side}")))?;
    let mut n = 1usize;
    for dim in &d.shape {
        n = n
            .checked_mul(sizes.resolve(dim)?)
            .ok_or_else(|| Error::InvalidArgument(format!("{side} `{}` is too large", d.name)))?;
    }
    Ok(n)
}

/// Checks the ONNX model's own I/O against the manifest: names in order, f32, ranks, and every
/// fixed dimension; a dimension the manifest calls symbolic must not be fixed in the model.
fn check_onnx_io(graph: &str, model: &TypedModel, declared: &GraphDesc) -> Result<()> {
    let bad = |m: String| Error::BundleContract(format!("graph `{graph}`: {m}"));
    let io_err = |e: TractError| tract_err(graph, "reading I/O", e);
    let ins = model.input_outlets().map_err(io_err)?;
    let outs = model.output_outlets().map_err(io_err)?;
    for (side, outlets, descs) in [
        ("input", ins, &declared.inputs),
        ("output", outs, &declared.outputs),
    ] {
        if outlets.len() != descs.len() {
            let names: Vec<String> = outlets.iter().map(|o| io_name(model, side, *o)).collect();
            return Err(bad(format!(
                "the ONNX model has {} {side}s {names:?}, the manifest lists {}",
                outlets.len(),
                descs.len()
            )));
        }
        for (k, (outlet, desc)) in outlets.iter().zip(descs.iter()).enumerate() {
            let got_name = io_name(model, side, *outlet);
            if got_name != desc.name {
                return Err(bad(format!(
                    "{side} {k} is `{got_name}` in the ONNX model, `{}` in the manifest",
                    desc.name
                )));
            }
            let fact = model.outlet_fact(*outlet).map_err(io_err)?;
            if fact.datum_type != f32::datum_type() {
                return Err(bad(format!(
                    "{side} `{got_name}` is {:?}, expected f32",
                    fact.datum_type
                )));
            }
            let shape: Vec<TDim> = fact.shape.iter().cloned().collect();
            let shown = || {
                format!(
                    "({})",
                    shape
                        .iter()
                        .map(|d| d.to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            };
            if shape.len() != desc.shape.len() {
                return Err(bad(format!(
                    "{side} `{got_name}` has rank {} {} in the ONNX model, the manifest says {}",
                    shape.len(),
                    shown(),
                    shape_string(&desc.shape)
                )));
            }
            for (a, (got, want)) in shape.iter().zip(desc.shape.iter()).enumerate() {
                let ok = match (got.as_i64(), want) {
                    (Some(g), Dim::Fixed(w)) => g >= 0 && g as u64 == *w,
                    // A fixed size where the manifest needs a symbol (a batch fixed at 1, say).
                    (Some(_), Dim::Symbol(_)) => false,
                    // Symbolic where the manifest fixes it: tract resolves it at run time, but
                    // the contract says fixed; reject so the two sides stay in step.
                    (None, Dim::Fixed(_)) => false,
                    (None, Dim::Symbol(_)) => true,
                };
                if !ok {
                    return Err(bad(format!(
                        "{side} `{got_name}` axis {a} is {} in the ONNX model ({}), the manifest says {}",
                        got,
                        shown(),
                        shape_string(&desc.shape)
                    )));
                }
            }
        }
    }
    Ok(())
}

fn io_name(model: &TypedModel, side: &str, outlet: OutletId) -> String {
    if side == "input" {
        model.node(outlet.node).name.clone()
    } else {
        model
            .outlet_label(outlet)
            .map(str::to_string)
            .unwrap_or_else(|| model.node(outlet.node).name.clone())
    }
}

/// Per-user run state of one [`Graph`]: tract's state plus its input tensors, which persist
/// between runs. Callers either pass slices to [`GraphState::run`] (copied in), or write the
/// tensors in place ([`GraphState::prepare`], [`GraphState::input_mut`],
/// [`GraphState::run_prepared`]): what they leave untouched keeps its value from the previous
/// run, so large inputs that rarely change (the style caches) are written once.
/// `Send`, not shared: one per character or per batch.
#[derive(Debug)]
pub struct GraphState {
    graph: Graph,
    state: State,
    /// Input tensors by canonical index, shaped for `prepared`.
    inputs: Vec<Option<Arc<Tensor>>>,
    /// The sizes the input tensors have, once [`GraphState::prepare`]d.
    prepared: Option<Sizes>,
    /// Whether tract holds the outputs of a successful run.
    has_outputs: bool,
}

impl GraphState {
    pub fn graph(&self) -> &Graph {
        &self.graph
    }

    /// Shapes the input tensors for `sizes`: those of another shape are replaced by zeros,
    /// the others keep their contents. Returns whether any was replaced. Ends the readability
    /// of the last run's outputs. Allocates nothing when the sizes repeat.
    pub fn prepare(&mut self, sizes: &Sizes) -> Result<bool> {
        let g = &self.graph.inner;
        if sizes.batch == 0 {
            return Err(Error::InvalidArgument(format!(
                "graph `{}`: batch must be at least 1",
                g.name
            )));
        }
        // Tract holds the inputs and outputs of the last run until its turn is reset.
        if self.has_outputs {
            self.has_outputs = false;
            let _ = self.state.reset_turn();
        }
        if self.prepared.as_ref() == Some(sizes) {
            return Ok(false);
        }
        self.prepared = None;
        let mut replaced = false;
        let mut shape: TVec<usize> = TVec::new();
        for (i, desc) in g.inputs.iter().enumerate() {
            shape.clear();
            for d in &desc.shape {
                shape.push(sizes.resolve(d)?);
            }
            shape
                .iter()
                .try_fold(1usize, |a, &b| a.checked_mul(b))
                .ok_or_else(|| {
                    Error::InvalidArgument(format!(
                        "graph `{}` input `{}` is too large",
                        g.name, desc.name
                    ))
                })?;
            if !matches!(&self.inputs[i], Some(t) if t.shape() == &shape[..]) {
                self.inputs[i] = Some(Arc::new(Tensor::zero::<f32>(&shape).map_err(|e| {
                    Error::Inference(format!("allocating `{}`: {e:#}", desc.name))
                })?));
                replaced = true;
            }
        }
        self.prepared = Some(*sizes);
        Ok(replaced)
    }

    /// Calls `f` on canonical input `i`, as [`GraphState::prepare`] shaped it, to write it in
    /// place.
    pub fn with_input_mut<R>(&mut self, i: usize, f: impl FnOnce(&mut [f32]) -> R) -> Result<R> {
        let g = &self.graph.inner;
        if self.prepared.is_none() || self.has_outputs {
            return Err(Error::InvalidArgument(format!(
                "graph `{}`: prepare the inputs first",
                g.name
            )));
        }
        let name = |i: usize| g.inputs.get(i).map_or("?", |d| d.name.as_str());
        let t = self
            .inputs
            .get_mut(i)
            .and_then(Option::as_mut)
            .ok_or_else(|| {
                Error::InvalidArgument(format!("graph `{}` has no input {i}", g.name))
            })?;
        let t = Arc::get_mut(t).ok_or_else(|| {
            Error::Inference(format!("input `{}`: tensor unexpectedly shared", name(i)))
        })?;
        let mut view = t
            .try_as_plain_ram_mut()
            .map_err(|e| Error::Inference(format!("input `{}`: {e:#}", name(i))))?;
        let slice = view
            .as_slice_mut::<f32>()
            .map_err(|e| Error::Inference(format!("input `{}`: {e:#}", name(i))))?;
        Ok(f(slice))
    }

    /// Runs the graph on the input tensors as they are. The outputs stay readable through
    /// [`GraphState::output`] until the next [`GraphState::prepare`] or run.
    pub fn run_prepared(&mut self) -> Result<()> {
        self.run_prepared_with(tract_onnx::tract_core::plan::eval)
    }

    /// [`GraphState::run_prepared`] with each node timed: `record(op, node, output_shape,
    /// seconds)` per node, `clock` in seconds. For profiling (`examples/step_op_profile.rs`);
    /// the timing closure around every node costs a little.
    pub fn run_prepared_profiled(
        &mut self,
        clock: impl Fn() -> f64,
        mut record: impl FnMut(&str, &str, &[usize], f64),
    ) -> Result<()> {
        self.run_prepared_with(|ctx, state, node, inputs| {
            let t0 = clock();
            let r = tract_onnx::tract_core::plan::eval(ctx, state, node, inputs);
            let dt = clock() - t0;
            let shape = match &r {
                Ok(out) => out.first().map_or(&[][..], |t| t.shape()),
                Err(_) => &[],
            };
            record(node.op().name().as_ref(), &node.name, shape, dt);
            r
        })
    }

    fn run_prepared_with<E>(&mut self, eval: E) -> Result<()>
    where
        E: for<'a, 'b, 'c> FnMut(
            &'a tract_onnx::tract_core::plan::EvalContext<'a>,
            Option<&'b mut (dyn tract_onnx::tract_core::ops::OpState + 'static)>,
            &'c TypedNode,
            TVec<TValue>,
        ) -> TractResult<TVec<TValue>>,
    {
        let g = &self.graph.inner;
        if self.prepared.is_none() || self.has_outputs {
            return Err(Error::InvalidArgument(format!(
                "graph `{}`: prepare the inputs first",
                g.name
            )));
        }
        let name = &g.name;
        // Inputs go in one by one (no vector of them to allocate); the outputs stay in tract's
        // state, read by reference, and are released by the next `prepare`.
        let (state, inputs) = (&mut self.state, &self.inputs);
        let r = catch_unwind(AssertUnwindSafe(|| -> TractResult<()> {
            for (i, t) in inputs.iter().enumerate() {
                let t = t
                    .as_ref()
                    .ok_or_else(|| TractError::msg("input not prepared"))?;
                state.set_input(g.input_to_onnx[i], TValue::from_const(t.clone()))?;
            }
            state.exec_plan_with_eval(eval)
        }));
        match r {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                // A failed run leaves values and resolved symbols behind (a later run at
                // another batch size would clash with them): reset.
                let _ = self.state.reset_turn();
                return Err(Error::Inference(format!("graph `{name}`: {e:#}")));
            }
            Err(p) => {
                // Start afresh after a panic.
                if let Ok(fresh) = g.plan.spawn() {
                    self.state = fresh;
                }
                return Err(Error::Inference(format!(
                    "graph `{name}`: tract panicked: {}",
                    panic_message(&*p)
                )));
            }
        }
        self.has_outputs = true;
        for i in 0..g.outputs.len() {
            if let Err(e) = self.output_tensor(i) {
                self.has_outputs = false;
                let _ = self.state.reset_turn();
                return Err(Error::Inference(format!(
                    "graph `{name}` produced no output `{}`: {e}",
                    g.outputs[i].name
                )));
            }
        }
        Ok(())
    }

    /// Runs the graph. `inputs[i]` holds canonical input `i`, exactly `graph.input_len(i)` floats
    /// for `sizes`. The outputs stay readable through [`GraphState::output`] until the next run.
    pub fn run(&mut self, sizes: &Sizes, inputs: &[&[f32]]) -> Result<()> {
        let g = self.graph.clone();
        let g = &g.inner;
        if inputs.len() != g.inputs.len() {
            return Err(Error::InvalidArgument(format!(
                "graph `{}` takes {} inputs, got {}",
                g.name,
                g.inputs.len(),
                inputs.len()
            )));
        }
        self.prepare(sizes)?;
        for (i, data) in inputs.iter().enumerate() {
            let len = self.with_input_mut(i, |target| {
                if data.len() == target.len() {
                    target.copy_from_slice(data);
                }
                target.len()
            })?;
            if data.len() != len {
                return Err(Error::WrongSize(format!(
                    "graph `{}` input `{}`: {} floats given, {len} expected for {sizes:?}",
                    g.name,
                    g.inputs[i].name,
                    data.len(),
                )));
            }
        }
        self.run_prepared()
    }

    /// Canonical output `i` of the last successful run, C order.
    pub fn output(&self, i: usize) -> Result<&[f32]> {
        let t = self.output_tensor(i)?;
        t.try_as_plain_ram()
            .and_then(|v| v.as_slice::<f32>())
            .map_err(|e| Error::Inference(format!("output {i}: {e:#}")))
    }

    /// Shape of canonical output `i` of the last successful run.
    pub fn output_shape(&self, i: usize) -> Result<&[usize]> {
        Ok(self.output_tensor(i)?.shape())
    }

    fn output_tensor(&self, i: usize) -> Result<&Tensor> {
        let g = &self.graph.inner;
        let k = *g.output_to_onnx.get(i).ok_or_else(|| {
            Error::InvalidArgument(format!("graph `{}` has no output {i}", g.name))
        })?;
        if !self.has_outputs {
            return Err(Error::Inference(format!(
                "graph `{}`: no outputs (run first)",
                g.name
            )));
        }
        self.state
            .output(k)
            .map(|v| &**v)
            .map_err(|e| Error::Inference(format!("graph `{}` output {i}: {e:#}", g.name)))
    }

    /// Runs and copies every output into `outputs` (canonical order, exact lengths).
    pub fn run_into(
        &mut self,
        sizes: &Sizes,
        inputs: &[&[f32]],
        outputs: &mut [&mut [f32]],
    ) -> Result<()> {
        let name = self.graph.inner.name.clone();
        if outputs.len() != self.graph.inner.outputs.len() {
            return Err(Error::InvalidArgument(format!(
                "graph `{name}` has {} outputs, {} buffers given",
                self.graph.inner.outputs.len(),
                outputs.len()
            )));
        }
        self.run(sizes, inputs)?;
        for (i, out) in outputs.iter_mut().enumerate() {
            let src = self.output(i)?;
            if src.len() != out.len() {
                return Err(Error::WrongSize(format!(
                    "graph `{name}` output `{}`: {} floats produced, buffer holds {}",
                    self.graph.inner.outputs[i].name,
                    src.len(),
                    out.len()
                )));
            }
            out.copy_from_slice(src);
        }
        Ok(())
    }
}

/// All graphs of a bundle, loaded and checked. Immutable; share through `Arc`.
#[derive(Debug, Clone)]
pub struct Nets {
    pub style: Graph,
    pub target: Graph,
    pub step: Graph,
    /// `step` with the eight style caches at batch 1, broadcast over the batch: for rows that
    /// share one style, whose keys and values tract then packs once per run instead of once
    /// per row. `None` where the graph cannot broadcast them.
    pub step_shared: Option<Graph>,
    pub phase: Graph,
    pub pae: Option<Graph>,
}

impl Nets {
    /// Loads every graph of `bundle` and checks its I/O against the manifest. Does not dry-run.
    /// `weights`: how the graphs hold their weight matrices.
    pub fn from_bundle(bundle: &Bundle, weights: WeightFormat) -> Result<Nets> {
        let m = bundle.manifest();
        let weights = &WeightStore::new(weights);
        let load = |name: &str, broadcast: &[&str]| -> Result<Graph> {
            let bytes = bundle.graph_bytes(name).ok_or_else(|| {
                Error::BundleContract(format!("the bundle has no graph `{name}`"))
            })?;
            let declared = m.graphs.get(name).ok_or_else(|| {
                Error::BundleContract(format!("the manifest lists no graph `{name}`"))
            })?;
            let canonical = m
                .expected_graph(name)
                .ok_or_else(|| Error::BundleContract(format!("unknown graph `{name}`")))?;
            Graph::from_onnx_broadcast(name, bytes, declared, &canonical, broadcast, weights)
        };
        let step = load("step", &[])?;
        Ok(Nets {
            style: load("style", &[])?,
            target: load("target", &[])?,
            step_shared: load("step", &STYLE_OUTPUTS).ok(),
            step,
            phase: load("phase", &[])?,
            pae: if m.graphs.contains_key("pae") {
                Some(load("pae", &[])?)
            } else {
                None
            },
        })
    }

    /// Every graph's [`Graph::compact`] report, summed.
    pub fn compact(&self) -> CompactReport {
        let graphs = [Some(&self.style), Some(&self.target), Some(&self.step)]
            .into_iter()
            .chain([
                self.step_shared.as_ref(),
                Some(&self.phase),
                self.pae.as_ref(),
            ]);
        graphs.flatten().fold(CompactReport::default(), |a, g| {
            let c = g.compact();
            CompactReport {
                products: a.products + c.products,
                f32_bytes: a.f32_bytes + c.f32_bytes,
                packed_bytes: a.packed_bytes + c.packed_bytes,
                kept_f32: a.kept_f32 + c.kept_f32,
            }
        })
    }

    /// Runs each graph once at batch 1 on zeros (the step graph on the style graph's own
    /// caches) and checks that every output has the expected shape and is finite.
    pub fn dry_run(&self, m: &Manifest) -> Result<()> {
        let check = |state: &GraphState, sizes: &Sizes| -> Result<()> {
            let g = state.graph();
            for (i, d) in g.outputs().iter().enumerate() {
                let shape = state.output_shape(i)?;
                let want: Vec<usize> = d
                    .shape
                    .iter()
                    .map(|x| sizes.resolve(x))
                    .collect::<Result<_>>()?;
                if shape != &want[..] {
                    return Err(Error::BundleContract(format!(
                        "dry run: graph `{}` output `{}` has shape {shape:?}, expected {want:?}",
                        g.name(),
                        d.name
                    )));
                }
                let v = state.output(i)?;
                if let Some(k) = v.iter().position(|x| !x.is_finite()) {
                    return Err(Error::BundleContract(format!(
                        "dry run: graph `{}` output `{}`[{k}] = {} on zero input",
                        g.name(),
                        d.name,
                        v[k]
                    )));
                }
            }
            Ok(())
        };
        let zeros = |g: &Graph, sizes: &Sizes| -> Result<Vec<Vec<f32>>> {
            (0..g.inputs().len())
                .map(|i| Ok(vec![0.0f32; g.input_len(i, sizes)?]))
                .collect()
        };
        let run = |g: &Graph, sizes: Sizes| -> Result<GraphState> {
            let mut state = g.spawn()?;
            let data = zeros(g, &sizes)?;
            let refs: Vec<&[f32]> = data.iter().map(Vec::as_slice).collect();
            state.run(&sizes, &refs).map_err(|e| e.context("dry run"))?;
            Ok(state)
        };

        // style: a clip of the shortest accepted length.
        let frames = (m.style_clip.min_frames as usize).saturating_sub(1).max(1);
        let style = run(
            &self.style,
            Sizes {
                batch: 1,
                frames,
                style_frames: 0,
            },
        )?;
        let style_frames = style
            .output_shape(io::style::FILM1_KEYS)?
            .get(1)
            .copied()
            .unwrap_or(0);
        if style_frames == 0 {
            return Err(Error::BundleContract(format!(
                "dry run: the style graph gives no key frames for a {frames}-column clip"
            )));
        }
        let style_sizes = Sizes {
            batch: 1,
            frames,
            style_frames,
        };
        check(&style, &style_sizes)?;
        let caches: Vec<Vec<f32>> = (0..STYLE_OUTPUTS.len())
            .map(|i| style.output(i).map(<[f32]>::to_vec))
            .collect::<Result<_>>()?;

        for g in [&self.target, &self.phase]
            .into_iter()
            .chain(self.pae.as_ref())
        {
            let state = run(g, Sizes::batch(1))?;
            check(&state, &Sizes::batch(1))?;
        }

        // step: zeros, with the style caches above.
        let sizes = Sizes {
            batch: 1,
            frames: 0,
            style_frames,
        };
        let mut data = zeros(&self.step, &sizes)?;
        for (k, c) in caches.into_iter().enumerate() {
            data[io::step::FILM_FIRST + k] = c;
        }
        let mut state = self.step.spawn()?;
        let refs: Vec<&[f32]> = data.iter().map(Vec::as_slice).collect();
        state.run(&sizes, &refs).map_err(|e| e.context("dry run"))?;
        check(&state, &sizes)?;
        // The shared-style plan must give what the per-row one does (at batch 1 the inputs
        // are the same tensors).
        if let Some(g) = &self.step_shared {
            let mut shared = g.spawn()?;
            shared
                .run(&sizes, &refs)
                .map_err(|e| e.context("dry run"))?;
            check(&shared, &sizes)?;
            for (i, d) in g.outputs().iter().enumerate() {
                let (a, b) = (state.output(i)?, shared.output(i)?);
                let worst = a
                    .iter()
                    .zip(b)
                    .map(|(x, y)| (x - y).abs() / x.abs().max(1.0))
                    .fold(0.0f32, f32::max);
                if worst > 1e-5 {
                    return Err(Error::BundleContract(format!(
                        "dry run: the shared-style step plan's `{}` differs from the per-row \
                         plan's by {worst:e} (relative)",
                        d.name
                    )));
                }
            }
        }
        Ok(())
    }
}

// Characters keep their states in a process-wide registry and models are shared across
// threads: keep these properties from regressing silently.
const _: () = {
    const fn send<T: Send>() {}
    const fn send_sync<T: Send + Sync>() {}
    send::<GraphState>();
    send_sync::<Graph>();
    send_sync::<Nets>();
};

#[cfg(test)]
mod tests {
    use super::*;

    /// The passes are matched by name: a tract that renames them must fail here rather than
    /// silently split the products again.
    #[test]
    fn the_skipped_declutter_passes_exist_in_tract() {
        let passes = tract_onnx::tract_core::optim::Optimizer::declutter().passes;
        for want in SKIPPED_DECLUTTER_PASSES {
            assert_eq!(
                passes
                    .iter()
                    .filter(|p| format!("{p:?}").starts_with(want))
                    .count(),
                1,
                "tract's declutter has no pass `{want}`: {passes:?}"
            );
        }
        let kept = passes
            .iter()
            .filter(|p| !is_skipped_pass(p.as_ref()))
            .count();
        assert_eq!(kept, passes.len() - SKIPPED_DECLUTTER_PASSES.len());
    }

    /// What loading does to the shipped step graph: ELU is one op, per-row attention products
    /// are [`ops::RowProduct`]s, and element-wise binary ops on equal shapes are specialised
    /// (tract leaves them generic unless it can prove the symbolic batch is at least 1). The
    /// generic form made the step 12% slower at batch 64.
    /// With compact weights every weight product of the step plans is a `CompactProduct`
    /// with its bias folded in: no tract product is left with a constant operand, and no
    /// constant `Add` of a product's width follows one.
    #[test]
    fn compact_weights_take_every_step_product_and_its_bias() {
        let bytes = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/models/default.rsmt"))
            .expect("models/default.rsmt");
        for weights in [WeightFormat::F16, WeightFormat::Bf16] {
            let options = crate::model::ModelOptions { weights };
            let model = crate::model::Model::from_bytes_with(&bytes, options).unwrap();
            let mut held = Vec::new();
            for graph in [Some(&model.nets().step), model.nets().step_shared.as_ref()] {
                let graph = graph.unwrap();
                let m = graph.inner.plan.model();
                let products: Vec<_> = m
                    .nodes()
                    .iter()
                    .filter_map(|n| n.op_as::<compact::CompactProduct>())
                    .collect();
                let mut at: Vec<_> = products.iter().map(|p| p.weights_at()).collect();
                at.sort();
                held.push(at);
                assert_eq!(products.len(), 19, "{weights}");
                assert_eq!(graph.compact().products, 19);
                assert!(
                    products.iter().all(|p| p.has_bias()),
                    "{weights}: a bias left out"
                );
                // The ELUs right after a product: two in the sampler's head, two in the
                // decoder's gate network.
                let elus = products.iter().filter(|p| p.has_elu()).count();
                assert_eq!(elus, 4, "{weights}");
                for node in m.nodes() {
                    let name = node.op().name();
                    if name.contains("MatMul") {
                        let facts = m.node_input_facts(node.id).unwrap();
                        // (A scale or a bias, fused by tract into the attention's products, is
                        // fine: a matrix is not.)
                        let matrix = |k: &Tensor| k.shape().iter().filter(|&&d| d > 1).count() > 1;
                        assert!(
                            facts
                                .iter()
                                .all(|f| f.konst.as_deref().is_none_or(|k| !matrix(k))),
                            "{weights}: {node} still has a constant operand: {facts:?}"
                        );
                    }
                }
            }
            // The two plans hold one copy of the weights; the second packed nothing new.
            assert_eq!(held[0], held[1], "{weights}");
            let shared = model.nets().step_shared.as_ref().unwrap().compact();
            assert_eq!((shared.products, shared.packed_bytes), (19, 0), "{weights}");
        }
    }

    #[test]
    fn the_step_plans_have_rsmt_ops_and_specialised_binary_ops() {
        let bytes = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/models/default.rsmt"))
            .expect("models/default.rsmt");
        let model = crate::model::Model::from_bytes(&bytes).unwrap();
        for graph in [Some(&model.nets().step), model.nets().step_shared.as_ref()] {
            let m = graph.unwrap().inner.plan.model();
            let ops: Vec<String> = m
                .nodes()
                .iter()
                .map(|n| n.op().name().to_string())
                .collect();
            assert!(ops.iter().any(|o| o == "Elu"), "{ops:?}");
            // The manifold decoder's three mixture-of-experts blends, the first two with
            // their ELU.
            let blends = ops.iter().filter(|o| *o == "ExpertBlend").count();
            assert_eq!(blends, 3, "{ops:?}");
            // The phase update's broadcasting products and clamps (13), and more in f32.
            let narrow = ops.iter().filter(|o| *o == "NarrowBinary").count();
            assert!(narrow >= 13, "{narrow}: {ops:?}");
            assert!(
                !ops.iter().any(|o| o == "Iff"),
                "ELU left expanded: {ops:?}"
            );
            // The per-row plan's style attention reads its caches in place; the shared plan's
            // broadcast caches stay with tract's products.
            let row_products = ops.iter().filter(|o| *o == "RowProduct").count();
            let per_row = std::ptr::eq(graph.unwrap(), &model.nets().step);
            assert_eq!(row_products, if per_row { 4 } else { 0 }, "{ops:?}");
            for node in m.nodes() {
                if matches!(node.op().name().as_ref(), "Add" | "Sub" | "Mul") {
                    let facts = m.node_input_facts(node.id).unwrap();
                    // tract keeps the generic form for fewer than 32 elements.
                    let wide = facts[0].shape.last().and_then(|d| d.to_i64().ok()) >= Some(32);
                    assert!(
                        !wide || facts[0].shape != facts[1].shape,
                        "generic binary op on equal shapes {:?}: {node}",
                        facts[0].shape
                    );
                }
            }
        }
    }
}
