//! Operators rsmt gives tract-onnx in place of its own expansions, where the expansion is
//! measurably slower on our graphs (`examples/step_op_profile.rs` shows the effect).
//!
//! - `Elu`: tract-onnx expands ONNX `Elu` into four nodes (`Exp`, `Sub`, `LT`, `Iff`), four
//!   passes over the tensor and three temporaries. This is one in-place element-wise op.
//! - `RowProduct`: a per-row matrix-vector product, for the per-row step plan's style
//!   attention, where every row has its own keys and values (`batch × T' × style` each).
//!   tract's matrix product packs those operands on every run (30 MB a run at batch 64, most
//!   of that plan's cost); this reads them in place, once.
//! - `ExpertBlend`: the mixture-of-experts blend (a `Mul` by the gate and a `Reduce<Sum>` over
//!   the experts, then its ELU) as one pass, with the bits of the nodes it replaces.
//! - `NarrowBinary`: broadcasting f32 binary ops on narrow tensors, which tract keeps in its
//!   generic per-element form, as one plain loop with the same bits.
use tract_onnx::model::ParsingContext;
use tract_onnx::pb::NodeProto;
use tract_onnx::tract_core::ops::element_wise::{ElementWiseMiniOp, ElementWiseOp};
use tract_onnx::tract_hir::internal::*;
use tract_onnx::tract_hir::ops::element_wise::ElementWiseIntoHir;

pub use super::compact::Elu;

/// tract-onnx with rsmt's operators registered.
pub fn onnx() -> tract_onnx::Onnx {
    let mut onnx = tract_onnx::onnx();
    onnx.op_register.insert("Elu", elu);
    onnx
}

fn elu(
    _ctx: &ParsingContext,
    node: &NodeProto,
) -> TractResult<(Box<dyn InferenceOp>, Vec<String>)> {
    let alpha: f32 = node.get_attr_opt("alpha")?.unwrap_or(1.0);
    Ok((
        ElementWiseOp(Box::new(Elu { alpha }), None).into_hir(),
        vec![],
    ))
}

impl ElementWiseMiniOp for Elu {
    fn name(&self) -> String {
        "Elu".to_string()
    }

    fn eval_in_place(&self, t: &mut Tensor, out_dt: Option<DatumType>) -> TractResult<()> {
        let dt = out_dt.unwrap_or(t.datum_type());
        let mut plain = t.try_as_plain_ram_mut()?;
        if dt == f32::datum_type() {
            self.apply_in_place(plain.as_slice_mut::<f32>()?);
        } else if dt == f64::datum_type() {
            let alpha = f64::from(self.alpha);
            for x in plain.as_slice_mut::<f64>()? {
                if *x <= 0.0 {
                    *x = alpha * x.exp_m1();
                }
            }
        } else if dt == f16::datum_type() {
            for x in plain.as_slice_mut::<f16>()? {
                *x = f16::from_f32(self.apply(x.to_f32()));
            }
        } else {
            bail!("Elu does not support {dt:?}");
        }
        Ok(())
    }

    fn cost_per_element(&self, dt: DatumType) -> TVec<(Cost, usize)> {
        tvec!((Cost::FMA(dt), 2))
    }
}

/// tract's `Op` and `EvalOp` for one of rsmt's typed ops: named as its type, evaluated by its
/// `run` (inputs to the one output).
macro_rules! named_op {
    ($op:ident) => {
        impl Op for $op {
            fn name(&self) -> StaticName {
                stringify!($op).into()
            }
            op_as_typed_op!();
        }

        impl EvalOp for $op {
            op_out_of_plan!();

            fn eval(&self, _ctx: &EvalContext, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
                Ok(tvec!(self.run(inputs)?.into_tvalue()))
            }
        }
    };
}

/// A replacement of one node: the node whose outputs it takes over, its inputs, its op.
type Rewrite<O> = Option<(usize, Vec<OutletId>, O)>;

/// Runs `rewrite` on every node whose op is an `O`, in evaluation order, and applies the
/// replacements it returns. Returns how many.
fn rewrite_each<O: Op, N: TypedOp>(
    model: &mut TypedModel,
    rewrite: impl Fn(&TypedModel, &TypedNode, &O) -> TractResult<Rewrite<N>>,
) -> TractResult<usize> {
    let mut replaced = 0;
    for id in model.eval_order()? {
        let node = model.node(id);
        let Some(op) = node.op_as::<O>() else {
            continue;
        };
        let Some((target, inputs, new)) = rewrite(model, node, op)? else {
            continue;
        };
        let patch = TypedModelPatch::replace_single_op(model, model.node(target), &inputs, new)?;
        patch.apply(model)?;
        replaced += 1;
    }
    Ok(replaced)
}

/// Replaces the decluttered model's per-row matrix-vector products (`EinSum` `amk,ak->am` and
/// `ak,akn->an`, both operands computed, both with the same `a` axis) by [`RowProduct`].
/// Products whose operands broadcast over `a` (the shared-style plan's caches) are left to
/// tract, which packs the shared operand once. Returns how many were replaced.
pub fn use_row_products(model: &mut TypedModel) -> TractResult<usize> {
    use tract_onnx::tract_core::ops::einsum::EinSum;
    rewrite_each(model, |model, node, einsum: &EinSum| {
        if einsum.q_params.is_some() || einsum.operating_dt != f32::datum_type() {
            return Ok(None);
        }
        let kind = match canonical_axes(&einsum.axes).as_str() {
            "abc,ac->ab" => RowKind::MatVec,
            "ab,abc->ac" => RowKind::VecMat,
            _ => return Ok(None),
        };
        let f = model.node_input_facts(node.id)?;
        let fits = f
            .iter()
            .all(|f| f.datum_type == f32::datum_type() && f.konst.is_none())
            && f[0].shape[0] == f[1].shape[0];
        Ok(fits.then(|| (node.id, node.inputs.clone(), RowProduct { kind })))
    })
}

/// Replaces each mixture-of-experts blend of the decluttered model, `Σₑ y[r, e, :] · g[r, e]`
/// written as a `Mul` of the experts' outputs `y` (`rows × E × n`) by the gate `g`
/// (`rows × E × 1`) and a `Reduce<Sum>` over the experts' axis, by one [`ExpertBlend`]
/// (which also takes an [`Elu`] that alone reads the sum). Returns how many were replaced.
pub fn use_expert_blends(model: &mut TypedModel) -> TractResult<usize> {
    use tract_onnx::tract_core::ops::binary::TypedBinOp;
    use tract_onnx::tract_core::ops::element_wise::ElementWiseOp;
    use tract_onnx::tract_core::ops::math::Mul;
    use tract_onnx::tract_core::ops::nn::{Reduce, Reducer};
    rewrite_each(model, |model, node, reduce: &Reduce| {
        let id = node.id;
        if reduce.reducer != Reducer::Sum || reduce.axes.as_slice() != [1] {
            return Ok(None);
        }
        let mul = model.node(node.inputs[0].node);
        let is_mul = mul
            .op_as::<TypedBinOp>()
            .is_some_and(|b| b.0.is::<Mul>() && b.1.is_none());
        if !is_mul
            || mul.inputs.len() != 2
            || mul.outputs[0].successors.len() != 1
            || model.outputs.contains(&node.inputs[0])
        {
            return Ok(None);
        }
        let facts: TVec<TypedFact> = model
            .node_input_facts(mul.id)?
            .into_iter()
            .cloned()
            .collect();
        let one = 1.to_dim();
        let is_gate = |g: &TypedFact, y: &TypedFact| {
            g.rank() == 3
                && y.rank() == 3
                && g.shape[0] == y.shape[0]
                && g.shape[1] == y.shape[1]
                && g.shape[2] == one
                && y.shape[2] != one
                && y.shape[1].to_usize().is_ok()
                && y.shape[2].to_usize().is_ok()
        };
        let gi = if is_gate(&facts[1], &facts[0]) {
            1
        } else if is_gate(&facts[0], &facts[1]) {
            0
        } else {
            return Ok(None);
        };
        if facts.iter().any(|f| f.datum_type != f32::datum_type()) {
            return Ok(None);
        }
        let inputs = vec![mul.inputs[1 - gi], mul.inputs[gi]];
        // The ELU reading the sum, if it alone does.
        let elu = (node.outputs[0].successors.len() == 1
            && !model.outputs.contains(&OutletId::new(id, 0)))
        .then(|| node.outputs[0].successors[0].node)
        .and_then(|reader| {
            let e = model.node(reader).op_as::<ElementWiseOp>()?;
            let elu = e.0.downcast_ref::<Elu>().filter(|_| e.1.is_none())?;
            Some((reader, elu.alpha.to_bits()))
        });
        let op = ExpertBlend {
            elu: elu.map(|e| e.1),
        };
        Ok(Some((elu.map_or(id, |e| e.0), inputs, op)))
    })
}

/// `out[r, 0, j] = Σₑ y[r, e, j] · g[r, e, 0]`, the experts summed in order from zero (each
/// term rounded, then added): the bits of the `Mul` and `Reduce<Sum>` it replaces. Then the
/// folded ELU, if any (its `alpha` as f32 bits).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct ExpertBlend {
    elu: Option<u32>,
}

named_op!(ExpertBlend);

impl ExpertBlend {
    fn run(&self, inputs: TVec<TValue>) -> TractResult<Tensor> {
        // The experts' outputs and the gate.
        let [y, g] = &inputs[..] else {
            bail!("ExpertBlend takes two inputs, not {}", inputs.len());
        };
        let &[rows, experts, n] = y.shape() else {
            bail!("ExpertBlend: experts of shape {:?}", y.shape());
        };
        ensure!(
            g.shape() == [rows, experts, 1],
            "ExpertBlend: gate of shape {:?} for experts of shape {:?}",
            g.shape(),
            y.shape()
        );
        let (yv, gv) = (y.try_as_plain_ram()?, g.try_as_plain_ram()?);
        let (ys, gs) = (yv.as_slice::<f32>()?, gv.as_slice::<f32>()?);
        let mut out = Tensor::zero::<f32>(&[rows, 1, n])?;
        {
            let mut ov = out.try_as_plain_ram_mut()?;
            let os = ov.as_slice_mut::<f32>()?;
            for (r, o) in os.chunks_exact_mut(n).enumerate() {
                for e in 0..experts {
                    let ge = gs[r * experts + e];
                    let ye = &ys[(r * experts + e) * n..][..n];
                    for (o, v) in o.iter_mut().zip(ye) {
                        *o += v * ge;
                    }
                }
            }
            if let Some(alpha) = self.elu {
                Elu {
                    alpha: f32::from_bits(alpha),
                }
                .apply_in_place(os);
            }
        }
        Ok(out)
    }
}

impl TypedOp for ExpertBlend {
    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        let s = &inputs[0].shape;
        Ok(tvec!(f32::fact(tvec![
            s[0].clone(),
            1.to_dim(),
            s[2].clone()
        ])))
    }

    fn cost(&self, inputs: &[&TypedFact]) -> TractResult<TVec<(Cost, TDim)>> {
        Ok(tvec!((
            Cost::FMA(f32::datum_type()),
            inputs[0].shape.volume()
        )))
    }

    as_op!();
}

/// Replaces each f32 `Add`, `Sub`, `Mul`, `Min` or `Max` of the decluttered model that
/// broadcasts one operand into a narrow output (last axis under 32 values, where tract keeps
/// its generic, per-element broadcasting form: 8-10 µs for 640 values in the step's phase
/// update) by a [`NarrowBinary`]. Returns how many were replaced.
pub fn use_narrow_binaries(model: &mut TypedModel) -> TractResult<usize> {
    use tract_onnx::tract_core::ops::binary::TypedBinOp;
    use tract_onnx::tract_core::ops::math::{Add, Max, Min, Mul, Sub};
    rewrite_each(model, |model, node, bin: &TypedBinOp| {
        let id = node.id;
        let op = &bin.0;
        let kind = if op.is::<Add>() {
            BinaryKind::Add
        } else if op.is::<Sub>() {
            BinaryKind::Sub
        } else if op.is::<Mul>() {
            BinaryKind::Mul
        } else if op.is::<Min>() {
            BinaryKind::Min
        } else if op.is::<Max>() {
            BinaryKind::Max
        } else {
            return Ok(None);
        };
        if bin.1.is_some() || node.inputs.len() != 2 {
            return Ok(None);
        }
        let facts = model.node_input_facts(id)?;
        let out = &model.outlet_fact(OutletId::new(id, 0))?.shape;
        let narrow = out
            .last()
            .and_then(|d| d.to_usize().ok())
            .is_some_and(|d| d < 32);
        let fits = narrow
            && facts.iter().all(|f| f.datum_type == f32::datum_type())
            && facts[0].rank() == facts[1].rank()
            && facts[0].shape != facts[1].shape;
        Ok(fits.then(|| (id, node.inputs.clone(), NarrowBinary { kind })))
    })
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum BinaryKind {
    Add,
    Sub,
    Mul,
    Min,
    Max,
}

/// `a ∘ b` on f32 operands of one rank, each axis of size 1 broadcast (numpy's rule), in one
/// loop over the output: the same IEEE operation per element as tract's op (`f32::min` and
/// `f32::max` for `Min` and `Max`), so the same bits.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct NarrowBinary {
    kind: BinaryKind,
}

impl NarrowBinary {
    fn apply<F: Fn(f32, f32) -> f32>(
        f: F,
        (a, sa): (&[f32], &[usize]),
        (b, sb): (&[f32], &[usize]),
        shape: &[usize],
        out: &mut [f32],
    ) {
        let rank = shape.len();
        let inner = shape[rank - 1];
        let (ia, ib) = (sa[rank - 1], sb[rank - 1]);
        let mut index: TVec<usize> = tvec![0; rank - 1];
        for row in out.chunks_exact_mut(inner) {
            let (mut pa, mut pb) = (0, 0);
            for (d, &i) in index.iter().enumerate() {
                pa += i * sa[d];
                pb += i * sb[d];
            }
            for (j, o) in row.iter_mut().enumerate() {
                *o = f(a[pa + j * ia], b[pb + j * ib]);
            }
            // The next index over the outer axes, last fastest.
            for d in (0..rank - 1).rev() {
                index[d] += 1;
                if index[d] < shape[d] {
                    break;
                }
                index[d] = 0;
            }
        }
    }
}

named_op!(NarrowBinary);

impl NarrowBinary {
    fn run(&self, inputs: TVec<TValue>) -> TractResult<Tensor> {
        let [a, b] = &inputs[..] else {
            bail!("NarrowBinary takes two inputs, not {}", inputs.len());
        };
        let (sa, sb) = (a.shape(), b.shape());
        ensure!(
            sa.len() == sb.len() && !sa.is_empty(),
            "NarrowBinary: operands of shapes {sa:?} and {sb:?}"
        );
        let shape: TVec<usize> = tract_onnx::tract_core::broadcast::multi_broadcast(&[sa, sb])?;
        // Element strides, 0 along broadcast axes.
        let strides = |s: &[usize]| -> TVec<usize> {
            let mut st: TVec<usize> = tvec![0; s.len()];
            let mut step = 1;
            for d in (0..s.len()).rev() {
                st[d] = if s[d] == 1 { 0 } else { step };
                step *= s[d];
            }
            st
        };
        let (sta, stb) = (strides(sa), strides(sb));
        let (av, bv) = (a.try_as_plain_ram()?, b.try_as_plain_ram()?);
        let (xa, xb) = (av.as_slice::<f32>()?, bv.as_slice::<f32>()?);
        // Zeroed rather than uninitialised (no unsafe outside ffi/ and the kernels): these
        // tensors are narrow, so the fill is a few hundred floats; `apply` writes every element.
        let mut out = Tensor::zero::<f32>(&shape)?;
        if out.len() > 0 {
            let mut ov = out.try_as_plain_ram_mut()?;
            let o = ov.as_slice_mut::<f32>()?;
            let (a, b) = ((xa, &sta[..]), (xb, &stb[..]));
            match self.kind {
                BinaryKind::Add => Self::apply(|x, y| x + y, a, b, &shape, o),
                BinaryKind::Sub => Self::apply(|x, y| x - y, a, b, &shape, o),
                BinaryKind::Mul => Self::apply(|x, y| x * y, a, b, &shape, o),
                BinaryKind::Min => Self::apply(f32::min, a, b, &shape, o),
                BinaryKind::Max => Self::apply(f32::max, a, b, &shape, o),
            }
        }
        Ok(out)
    }
}

impl TypedOp for NarrowBinary {
    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        let shape = tract_onnx::tract_core::broadcast::multi_broadcast(&[
            &*inputs[0].shape,
            &*inputs[1].shape,
        ])?;
        Ok(tvec!(f32::fact(shape)))
    }

    as_op!();
}

/// `axes` written with its letters renamed `a`, `b`, ... in order of first use, so a pattern is
/// matched whatever letters tract picked: `amk,ak->am` becomes `abc,ac->ab`.
fn canonical_axes(axes: &tract_onnx::tract_core::axes::AxesMapping) -> String {
    let mut seen: Vec<char> = Vec::new();
    axes.to_string()
        .chars()
        .map(|c| {
            if !c.is_alphanumeric() {
                return c;
            }
            let k = seen.iter().position(|&s| s == c).unwrap_or_else(|| {
                seen.push(c);
                seen.len() - 1
            });
            char::from_u32('a' as u32 + k as u32).unwrap_or('?')
        })
        .collect()
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum RowKind {
    /// `y[a, m] = Σₖ x[a, m, k] · v[a, k]` (attention logits: keys × query).
    MatVec,
    /// `y[a, n] = Σₖ v[a, k] · x[a, k, n]` (attention output: weights × values).
    VecMat,
}

/// A matrix-vector product per row of the leading axis, on f32 operands read in place.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct RowProduct {
    kind: RowKind,
}

named_op!(RowProduct);

impl RowProduct {
    fn run(&self, inputs: TVec<TValue>) -> TractResult<Tensor> {
        let (a, b) = (&inputs[0], &inputs[1]);
        let (sa, sb) = (a.shape(), b.shape());
        let ranks = match self.kind {
            RowKind::MatVec => (3, 2),
            RowKind::VecMat => (2, 3),
        };
        ensure!(
            (sa.len(), sb.len()) == ranks && sa[0] == sb[0],
            "RowProduct {:?}: operands of shapes {sa:?} and {sb:?}",
            self.kind
        );
        let rows = sa[0];
        let (av, bv) = (a.try_as_plain_ram()?, b.try_as_plain_ram()?);
        let (x, y) = (av.as_slice::<f32>()?, bv.as_slice::<f32>()?);
        let out = match self.kind {
            RowKind::MatVec => {
                // a: [rows, m, k], b: [rows, k]
                let (m, k) = (sa[1], sa[2]);
                ensure!(sb[1] == k, "RowProduct: {sa:?} · {sb:?}");
                let mut out = Tensor::zero::<f32>(&[rows, m])?;
                let mut ov = out.try_as_plain_ram_mut()?;
                let o = ov.as_slice_mut::<f32>()?;
                for r in 0..rows {
                    let v = &y[r * k..(r + 1) * k];
                    for (i, o) in o[r * m..(r + 1) * m].iter_mut().enumerate() {
                        let base = (r * m + i) * k;
                        *o = dot(&x[base..base + k], v);
                    }
                }
                out
            }
            RowKind::VecMat => {
                // a: [rows, k], b: [rows, k, n]
                let (k, n) = (sa[1], sb[2]);
                ensure!(sb[1] == k, "RowProduct: {sa:?} · {sb:?}");
                let mut out = Tensor::zero::<f32>(&[rows, n])?;
                let mut ov = out.try_as_plain_ram_mut()?;
                let o = ov.as_slice_mut::<f32>()?;
                for r in 0..rows {
                    let o = &mut o[r * n..(r + 1) * n];
                    for p in 0..k {
                        let w = x[r * k + p];
                        let base = (r * k + p) * n;
                        for (o, v) in o.iter_mut().zip(&y[base..base + n]) {
                            *o += w * v;
                        }
                    }
                }
                out
            }
        };
        Ok(out)
    }
}

/// Dot product in 16 independent lanes (vectorised; the order of sums is fixed).
#[inline]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 16];
    let (ca, cb) = (a.chunks_exact(16), b.chunks_exact(16));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..16 {
            acc[l] += x[l] * y[l];
        }
    }
    let mut tail = 0.0;
    for (x, y) in ra.iter().zip(rb) {
        tail += x * y;
    }
    acc.iter().sum::<f32>() + tail
}

impl TypedOp for RowProduct {
    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        let (a, b) = (&inputs[0].shape, &inputs[1].shape);
        let dims = match self.kind {
            RowKind::MatVec => tvec![a[0].clone(), a[1].clone()],
            RowKind::VecMat => tvec![a[0].clone(), b[2].clone()],
        };
        Ok(tvec!(f32::fact(dims)))
    }

    fn cost(&self, inputs: &[&TypedFact]) -> TractResult<TVec<(Cost, TDim)>> {
        let big = if self.kind == RowKind::MatVec {
            inputs[0]
        } else {
            inputs[1]
        };
        Ok(tvec!((Cost::FMA(f32::datum_type()), big.shape.volume())))
    }

    as_op!();
}

/// The ops of `model` in evaluation order, by name (for tests of the rewrites).
#[cfg(test)]
pub(super) fn op_names(model: &TypedModel) -> Vec<String> {
    let order = model.eval_order().unwrap();
    order
        .iter()
        .map(|&i| model.node(i).op().name().to_string())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::super::compact::expm1_nonpositive;
    use super::*;

    fn run(op: &Elu, xs: &[f32]) -> Vec<f32> {
        let mut t = tensor1(xs);
        op.eval_in_place(&mut t, None).unwrap();
        t.try_as_plain_ram()
            .unwrap()
            .as_slice::<f32>()
            .unwrap()
            .to_vec()
    }

    #[test]
    fn elu_matches_its_definition() {
        let xs = [-30.0, -2.0, -1e-6, -0.0, 0.0, 1e-6, 0.5, 3.0, f32::INFINITY];
        for alpha in [1.0f32, 0.3] {
            let op = Elu { alpha };
            for (x, y) in xs.iter().zip(run(&op, &xs)) {
                let want = if *x > 0.0 {
                    *x
                } else {
                    (alpha as f64 * (*x as f64).exp_m1()) as f32
                };
                assert!(
                    y == want || (y - want).abs() <= 3e-7 * want.abs(),
                    "elu({x}) = {y}, not {want}"
                );
            }
        }
        let odd = run(
            &Elu { alpha: 1.0 },
            &[f32::NAN, f32::NEG_INFINITY, -1e30, -87.5],
        );
        assert!(odd[0].is_nan());
        assert_eq!(&odd[1..], &[-1.0, -1.0, -1.0]);
    }

    /// Both kinds against the plain sums, with lengths that are not multiples of the 16 lanes.
    #[test]
    fn row_products_match_their_sums() {
        let (rows, m, k, n) = (3usize, 5usize, 37usize, 19usize);
        let val = |i: usize| ((i * 7919) % 23) as f32 * 0.1 - 1.1;
        let t = |shape: &[usize], off: usize| {
            let len: usize = shape.iter().product();
            let data: Vec<f32> = (0..len).map(|i| val(i + off)).collect();
            Tensor::from_shape(shape, &data).unwrap().into_tvalue()
        };
        let ctx = EvalContext::out_of_plan();
        let get = |op: RowKind, a: TValue, b: TValue| -> Vec<f32> {
            let out = RowProduct { kind: op }.eval(&ctx, tvec!(a, b)).unwrap();
            let v = out[0].try_as_plain_ram().unwrap();
            v.as_slice::<f32>().unwrap().to_vec()
        };
        let (x, v) = (t(&[rows, m, k], 0), t(&[rows, k], 1000));
        let got = get(RowKind::MatVec, x.clone(), v.clone());
        let plain = |t: &TValue| -> Vec<f32> {
            let v = t.try_as_plain_ram().unwrap();
            v.as_slice::<f32>().unwrap().to_vec()
        };
        let (xs, vs) = (plain(&x), plain(&v));
        for r in 0..rows {
            for i in 0..m {
                let want: f64 = (0..k)
                    .map(|p| xs[(r * m + i) * k + p] as f64 * vs[r * k + p] as f64)
                    .sum();
                assert!(
                    (got[r * m + i] as f64 - want).abs() < 1e-4,
                    "matvec {r} {i}"
                );
            }
        }
        let (w, y) = (t(&[rows, k], 2000), t(&[rows, k, n], 3000));
        let got = get(RowKind::VecMat, w.clone(), y.clone());
        let (ws, ys) = (plain(&w), plain(&y));
        for r in 0..rows {
            for j in 0..n {
                let want: f64 = (0..k)
                    .map(|p| ws[r * k + p] as f64 * ys[(r * k + p) * n + j] as f64)
                    .sum();
                assert!(
                    (got[r * n + j] as f64 - want).abs() < 1e-4,
                    "vecmat {r} {j}"
                );
            }
        }
    }

    /// The bits of `m`'s first output, `m` optimised by tract and run on `inputs`.
    fn optimized_bits(m: &TypedModel, inputs: TVec<TValue>) -> Vec<u32> {
        let plan = m.clone().into_optimized().unwrap().into_runnable().unwrap();
        let out = plan.run(inputs).unwrap();
        let v = out[0].try_as_plain_ram().unwrap();
        v.as_slice::<f32>()
            .unwrap()
            .iter()
            .map(|x| x.to_bits())
            .collect()
    }

    /// A blend of `Mul` and `Reduce<Sum>` (then ELU, or not) becomes one [`ExpertBlend`] with
    /// the bits of the nodes it replaces.
    #[test]
    fn expert_blends_replace_mul_and_sum_with_the_same_bits() {
        use tract_onnx::tract_core::ops::element_wise::ElementWiseOp;
        use tract_onnx::tract_core::ops::math::mul;
        use tract_onnx::tract_core::ops::nn::{Reduce, Reducer};
        let (rows, experts, n) = (7usize, 8usize, 37usize);
        let graph = |elu: bool| -> TypedModel {
            let mut m = TypedModel::default();
            let y = m.add_source("y", f32::fact([rows, experts, n])).unwrap();
            let g = m.add_source("g", f32::fact([rows, experts, 1])).unwrap();
            let p = m.wire_node("mul", mul(), &[g, y]).unwrap()[0];
            let s = m
                .wire_node("sum", Reduce::new(tvec![1], Reducer::Sum), &[p])
                .unwrap()[0];
            let out = if elu {
                let op = ElementWiseOp(Box::new(Elu { alpha: 1.0 }), None);
                m.wire_node("elu", op, &[s]).unwrap()[0]
            } else {
                s
            };
            m.select_output_outlets(&[out]).unwrap();
            m
        };
        let val = |i: usize| ((i * 7919) % 1013) as f32 * 0.0137 - 6.9;
        let yv: Vec<f32> = (0..rows * experts * n).map(val).collect();
        let gv: Vec<f32> = (0..rows * experts).map(|i| val(i + 99) * 0.1).collect();
        let run = |m: &TypedModel| -> Vec<u32> {
            let y = Tensor::from_shape(&[rows, experts, n], &yv).unwrap();
            let g = Tensor::from_shape(&[rows, experts, 1], &gv).unwrap();
            optimized_bits(m, tvec!(y.into_tvalue(), g.into_tvalue()))
        };
        for elu in [false, true] {
            let want = run(&graph(elu));
            let mut m = graph(elu);
            assert_eq!(use_expert_blends(&mut m).unwrap(), 1);
            let ops = op_names(&m);
            assert_eq!(ops, ["Source", "Source", "ExpertBlend"], "elu {elu}");
            assert_eq!(run(&m), want, "elu {elu}");
        }
    }

    /// Each narrow broadcasting op, against tract's own, bit for bit (NaN and infinities
    /// among the values, a constant operand, broadcasts on either side and on several axes).
    #[test]
    fn narrow_binaries_give_tracts_bits() {
        use tract_onnx::tract_core::ops::binary::TypedBinOp;
        use tract_onnx::tract_core::ops::math::{add, max, min, mul, sub};
        let val = |i: usize| match i % 29 {
            0 => f32::NAN,
            1 => f32::INFINITY,
            2 => -0.0,
            _ => ((i * 7919) % 1013) as f32 * 0.0137 - 6.9,
        };
        type MakeOp = fn() -> TypedBinOp;
        let ops: [(&str, MakeOp); 5] = [
            ("add", add),
            ("sub", sub),
            ("mul", mul),
            ("min", min),
            ("max", max),
        ];
        let cases: [(&[usize], &[usize]); 4] = [
            (&[5, 10, 2], &[5, 10, 1]),
            (&[5, 10, 1], &[1, 1, 1]),
            (&[1, 10], &[5, 10]),
            (&[5, 1, 3], &[1, 4, 1]),
        ];
        for (name, op) in ops {
            for (sa, sb) in cases {
                let data = |s: &[usize], off: usize| {
                    let v: Vec<f32> = (0..s.iter().product()).map(|i| val(i + off)).collect();
                    Tensor::from_shape(s, &v).unwrap()
                };
                let graph = || -> TypedModel {
                    let mut m = TypedModel::default();
                    let a = m.add_source("a", f32::fact(sa)).unwrap();
                    let b = m.add_const("b", data(sb, 7)).unwrap();
                    let c = m.wire_node("op", op(), &[a, b]).unwrap()[0];
                    m.select_output_outlets(&[c]).unwrap();
                    m
                };
                let run = |m: &TypedModel| -> Vec<u32> {
                    optimized_bits(m, tvec!(data(sa, 0).into_tvalue()))
                };
                let want = run(&graph());
                let mut m = graph();
                assert_eq!(
                    use_narrow_binaries(&mut m).unwrap(),
                    1,
                    "{name} {sa:?} {sb:?}"
                );
                assert!(op_names(&m).iter().any(|o| o == "NarrowBinary"));
                assert_eq!(run(&m), want, "{name} {sa:?} {sb:?}");
            }
        }
    }

    /// Every 97th f32 from −100 to the smallest negative subnormal, against f64.
    #[test]
    fn expm1_is_within_two_ulp_over_the_negative_range() {
        let mut worst = 0.0f64;
        let (lo, hi) = ((-100.0f32).to_bits(), (-f32::from_bits(1)).to_bits());
        // Negative floats: larger bit patterns are further from zero.
        for bits in (hi..=lo).step_by(97) {
            let x = f32::from_bits(bits);
            let want = (x as f64).exp_m1();
            let got = expm1_nonpositive(x) as f64;
            let ulp = (want as f32).abs().max(f32::MIN_POSITIVE) as f64 * f32::EPSILON as f64;
            worst = worst.max((got - want).abs() / ulp);
        }
        assert!(worst <= 2.0, "worst error {worst} ulp");
    }
}
