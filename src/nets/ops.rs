//! Operators rsmt gives tract-onnx in place of its own expansions, where the expansion is
//! measurably slower on our graphs (`examples/step_op_profile.rs` shows the effect).
//!
//! - `Elu`: tract-onnx expands ONNX `Elu` into four nodes (`Exp`, `Sub`, `LT`, `Iff`), four
//!   passes over the tensor and three temporaries. This is one in-place element-wise op.
use tract_onnx::model::ParsingContext;
use tract_onnx::pb::NodeProto;
use tract_onnx::tract_core::ops::element_wise::{ElementWiseMiniOp, ElementWiseOp};
use tract_onnx::tract_hir::internal::*;
use tract_onnx::tract_hir::ops::element_wise::ElementWiseIntoHir;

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

/// ELU, as ONNX defines it: `x` where `x > 0`, else `alpha · (eˣ − 1)`; NaN stays NaN.
#[derive(Debug, Clone, PartialEq)]
pub struct Elu {
    pub alpha: f32,
}

// tract compares ops (to merge duplicates) through `Eq`; as its own element-wise ops do, a
// float field is compared with `==`.
impl Eq for Elu {}

impl Elu {
    #[inline(always)]
    fn apply(&self, x: f32) -> f32 {
        // `!(x <= 0)` rather than `x > 0`: NaN takes this side and is returned as it is.
        if !(x <= 0.0) {
            x
        } else {
            self.alpha * expm1_nonpositive(x)
        }
    }
}

/// `eˣ − 1` for `x ≤ 0`, within 2 ulp of the exact value (tested against f64 `exp_m1`), in
/// branch-free f32 arithmetic the compiler vectorises (libm's scalar `expm1f` was 7% of a
/// batched step). `x = n·ln2 + r` with `|r| ≤ ln2/2`; `eʳ − 1` by its Taylor series to `r⁷`
/// (truncation below 2e-8 relative); then `eˣ − 1 = 2ⁿ·(eʳ − 1) + (2ⁿ − 1)`, which keeps the
/// relative accuracy of small `x` (`n = 0`). Below −87, `eˣ` is under f32's smallest normal
/// and the result is −1.
#[inline(always)]
fn expm1_nonpositive(x: f32) -> f32 {
    const LN2_HI: f32 = 0.693_145_75; // ln 2 split in two for an exact `n·LN2_HI`
    const LN2_LO: f32 = 1.428_606_8e-6;
    const ROUND: f32 = 12_582_912.0; // 1.5·2²³: adding and subtracting it rounds to an integer
    let x = if x < -87.0 { -87.0 } else { x };
    let t = x * std::f32::consts::LOG2_E + ROUND;
    let n = t - ROUND;
    // n as an integer, read off `t`'s low mantissa bits (no float-to-int conversion, which
    // does not vectorise).
    let n_int = t.to_bits().wrapping_sub(ROUND.to_bits()) as i32;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let q = r + r
        * r
        * (1.0 / 2.0
            + r * (1.0 / 6.0
                + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0))))));
    // 2ⁿ from its exponent bits; n ∈ [−126, 0] here.
    let two_n = f32::from_bits(((n_int + 127) as u32) << 23);
    two_n * q + (two_n - 1.0)
}

impl ElementWiseMiniOp for Elu {
    fn name(&self) -> String {
        "Elu".to_string()
    }

    fn eval_in_place(&self, t: &mut Tensor, out_dt: Option<DatumType>) -> TractResult<()> {
        let dt = out_dt.unwrap_or(t.datum_type());
        let mut plain = t.try_as_plain_ram_mut()?;
        if dt == f32::datum_type() {
            for x in plain.as_slice_mut::<f32>()? {
                *x = self.apply(*x);
            }
        } else if dt == f64::datum_type() {
            let alpha = f64::from(self.alpha);
            for x in plain.as_slice_mut::<f64>()? {
                if !(*x > 0.0) {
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

#[cfg(test)]
mod tests {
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
