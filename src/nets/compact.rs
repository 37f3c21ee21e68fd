//! Compact weights: the graphs' constant weight matrices held as 16-bit floats (IEEE f16 or
//! bfloat16) and widened to f32 inside the product kernel, so a step reads half the weight
//! bytes. Activations, sums and every other op stay f32. Opt-in (docs/ARCHITECTURE.md §8: f32 is
//! the default and the golden path); the drift against f32 is tested
//! (`tests/core/compact_weights.rs`).
//!
//! tract folds 16-bit initializers to f32 at load and has no mixed-precision product on x86,
//! so [`use_compact_weights`] replaces each decluttered `EinSum` of a computed input and a
//! constant 2-D weight (`x · Wᵀ` or `x · W`, leading axes of `x` kept) by [`CompactProduct`].
//!
//! Weight layout: column blocks of [`LANES`] outputs; block `b` holds `[k][LANES]` 16-bit
//! values (outputs `b·LANES ..`, zero-padded past `n`), so the kernel streams each block once
//! and keeps it in L1 while every row of the batch uses it.
use std::sync::Arc;

use tract_onnx::tract_core::ops::einsum::EinSum;
use tract_onnx::tract_hir::internal::*;

/// How a model holds its weight matrices in memory.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum WeightFormat {
    /// As stored in the bundle, widened to f32 (tract's kernels). The default.
    #[default]
    F32,
    /// IEEE half precision: 11 significant bits, range ±65504.
    F16,
    /// bfloat16: 8 significant bits, f32's range.
    Bf16,
}

impl WeightFormat {
    pub const ALL: [WeightFormat; 3] = [WeightFormat::F32, WeightFormat::F16, WeightFormat::Bf16];

    pub fn name(self) -> &'static str {
        match self {
            WeightFormat::F32 => "f32",
            WeightFormat::F16 => "f16",
            WeightFormat::Bf16 => "bf16",
        }
    }

    pub fn from_name(s: &str) -> Option<WeightFormat> {
        Self::ALL.into_iter().find(|f| f.name() == s)
    }

    /// Whether `x` is finite in this format (f16 ends at ±65504).
    fn holds(self, x: f32) -> bool {
        match self {
            WeightFormat::F16 => x.abs() <= 65504.0,
            _ => x.is_finite(),
        }
    }

    /// Rounds to nearest, ties to even; f16 saturates to ±∞ past its range.
    fn encode(self, x: f32) -> u16 {
        match self {
            WeightFormat::F16 => f16::from_f32(x).to_bits(),
            _ => half::bf16::from_f32(x).to_bits(),
        }
    }
}

impl std::fmt::Display for WeightFormat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Output columns per weight block: one AVX-512 register, two AVX2 ones.
pub const LANES: usize = 16;

/// The product kernels, by the CPU features they need.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kernel {
    /// Plain Rust (any CPU).
    Portable,
    /// AVX2, FMA and F16C (x86-64 since 2013).
    Avx2,
    /// AVX-512 F: twice the lanes per instruction, for batches.
    Avx512,
}

impl Kernel {
    const ALL: [Kernel; 3] = [Kernel::Portable, Kernel::Avx2, Kernel::Avx512];

    fn is_available(self) -> bool {
        match self {
            Kernel::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
                    && std::arch::is_x86_feature_detected!("f16c")
            }
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 => {
                Kernel::Avx2.is_available() && std::arch::is_x86_feature_detected!("avx512f")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// The widest available (the detection is cached by std).
    fn best() -> Kernel {
        *Self::ALL
            .iter()
            .rev()
            .find(|k| k.is_available())
            .unwrap_or(&Kernel::Portable)
    }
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
    /// Branch-free (both sides computed, one selected), so that a loop of it vectorises.
    #[inline(always)]
    pub(super) fn apply(&self, x: f32) -> f32 {
        let negative = self.alpha * expm1_nonpositive(if x > 0.0 { 0.0 } else { x });
        // NaN is returned as it is.
        if x > 0.0 || x.is_nan() { x } else { negative }
    }

    /// [`Elu::apply`] on every element, 16 lanes at a time where the CPU has AVX-512.
    pub(super) fn apply_in_place(&self, xs: &mut [f32]) {
        elu_in_place(self, xs)
    }
}

/// `eˣ − 1` for `x ≤ 0`, within 2 ulp of the exact value (tested against f64 `exp_m1`), in
/// branch-free f32 arithmetic the compiler vectorises (libm's scalar `expm1f` was 7% of a
/// batched step). `x = n·ln2 + r` with `|r| ≤ ln2/2`; `eʳ − 1` by its Taylor series to `r⁷`
/// (truncation below 2e-8 relative); then `eˣ − 1 = 2ⁿ·(eʳ − 1) + (2ⁿ − 1)`, which keeps the
/// relative accuracy of small `x` (`n = 0`). Below −87, `eˣ` is under f32's smallest normal
/// and the result is −1.
#[inline(always)]
pub(super) fn expm1_nonpositive(x: f32) -> f32 {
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

/// [`Elu::apply`] on every element of `xs`. With AVX-512 the same scalar code is compiled
/// for it and vectorised 16 lanes wide; lanes compute exactly the scalar operations (no
/// contraction into FMAs, no reassociation), so the bits are the scalar loop's.
pub(super) fn elu_in_place(elu: &Elu, xs: &mut [f32]) {
    match Kernel::best() {
        // SAFETY: the AVX-512 kernel's CPU features are present.
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx512 => unsafe { x86::elu_avx512(elu, xs) },
        _ => elu_portable(elu, xs),
    }
}

fn elu_portable(elu: &Elu, xs: &mut [f32]) {
    for x in xs {
        *x = elu.apply(*x);
    }
}

/// A `k × n` weight matrix in 16-bit column blocks (module docs).
#[derive(Clone, PartialEq, Eq, Hash)]
pub struct CompactWeights {
    format: WeightFormat,
    k: usize,
    n: usize,
    blocks: Vec<u16>,
}

impl std::fmt::Debug for CompactWeights {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} {}x{}", self.format, self.k, self.n)
    }
}

impl CompactWeights {
    /// Packs `w`, whose element `(kk, j)` (contraction index, output index) is at
    /// `w[kk * k_stride + j * n_stride]`.
    fn pack(
        format: WeightFormat,
        w: &[f32],
        k: usize,
        n: usize,
        k_stride: usize,
        n_stride: usize,
    ) -> CompactWeights {
        let nb = n.div_ceil(LANES);
        let mut blocks = vec![0u16; nb * k * LANES];
        for b in 0..nb {
            for kk in 0..k {
                for l in 0..LANES {
                    let j = b * LANES + l;
                    if j < n {
                        blocks[(b * k + kk) * LANES + l] =
                            format.encode(w[kk * k_stride + j * n_stride]);
                    }
                }
            }
        }
        CompactWeights {
            format,
            k,
            n,
            blocks,
        }
    }

    pub fn bytes(&self) -> usize {
        self.blocks.len() * 2
    }

    /// `out[r, j] = Σₖ x[r, k] · w[k, j]` for `rows` rows (`x` is `rows × k`, `out` `rows × n`,
    /// both row-major). Each output is one FMA chain over `k` in order, from zero, in every
    /// kernel: the bits depend neither on the CPU's kernel nor on the batch around a row.
    pub fn product(&self, x: &[f32], rows: usize, out: &mut [f32]) {
        self.product_with(Kernel::best(), x, rows, out)
    }

    fn product_with(&self, kernel: Kernel, x: &[f32], rows: usize, out: &mut [f32]) {
        assert!(x.len() >= rows * self.k && out.len() >= rows * self.n);
        assert!(kernel.is_available());
        match kernel {
            // SAFETY: the kernel's CPU features are present; the slices' lengths were checked.
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 => unsafe { x86::product_avx512(self, x, rows, out) },
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 => unsafe { x86::product(self, x, rows, out) },
            _ => self.product_portable(x, rows, out),
        }
    }

    fn product_portable(&self, x: &[f32], rows: usize, out: &mut [f32]) {
        let (k, n) = (self.k, self.n);
        let widen = |v: u16| match self.format {
            WeightFormat::F16 => f16::from_bits(v).to_f32(),
            _ => f32::from_bits(u32::from(v) << 16),
        };
        for (b, block) in self.blocks.chunks_exact(k * LANES).enumerate() {
            let cols = LANES.min(n - b * LANES);
            for r in 0..rows {
                let xr = &x[r * k..(r + 1) * k];
                let mut acc = [0.0f32; LANES];
                for (&xv, wk) in xr.iter().zip(block.chunks_exact(LANES)) {
                    for l in 0..LANES {
                        acc[l] = xv.mul_add(widen(wk[l]), acc[l]);
                    }
                }
                out[r * n + b * LANES..][..cols].copy_from_slice(&acc[..cols]);
            }
        }
    }
}

/// The x86 kernels. Every output is one fused multiply-add chain over `k` in order, from 0,
/// whatever kernel or row group computes it: a row's result does not depend on the batch
/// around it. Independent chains (to hide the FMA latency) come from several rows or several
/// column blocks at once.
#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{CompactWeights, Elu, LANES, WeightFormat};
    use std::arch::x86_64::*;

    /// Eight f32 from eight 16-bit weights at `p`: IEEE halves when `HALF`, else bfloat16.
    #[inline(always)]
    unsafe fn widen8<const HALF: bool>(p: *const u16) -> __m256 {
        unsafe {
            let v = _mm_loadu_si128(p as *const __m128i);
            if HALF {
                _mm256_cvtph_ps(v)
            } else {
                _mm256_castsi256_ps(_mm256_slli_epi32(_mm256_cvtepu16_epi32(v), 16))
            }
        }
    }

    /// Sixteen f32 from sixteen 16-bit weights at `p`.
    #[inline(always)]
    unsafe fn widen16<const HALF: bool>(p: *const u16) -> __m512 {
        unsafe {
            let v = _mm256_loadu_si256(p as *const __m256i);
            if HALF {
                _mm512_cvtph_ps(v)
            } else {
                _mm512_castsi512_ps(_mm512_slli_epi32(_mm512_cvtepu16_epi32(v), 16))
            }
        }
    }

    /// Where one kernel call works: `R` rows from `x` (row stride `k`) and `B` column blocks
    /// from `w` (the first block's weights; block stride `k · LANES`), written at `out` (row
    /// stride `n`); the last block keeps `cols` of its 16 columns.
    #[derive(Clone, Copy)]
    struct Tile {
        x: *const f32,
        w: *const u16,
        out: *mut f32,
        k: usize,
        n: usize,
        cols: usize,
    }

    /// The first `cols` of `lanes` to `out`.
    #[inline(always)]
    unsafe fn store_cols(out: *mut f32, lanes: &[f32; LANES], cols: usize) {
        unsafe { std::ptr::copy_nonoverlapping(lanes.as_ptr(), out, cols) };
    }

    /// AVX2: `R` rows × `B` blocks, each block two 8-lane halves: `2 · R · B` accumulators.
    #[inline(always)]
    unsafe fn tile8<const R: usize, const B: usize, const HALF: bool>(t: Tile) {
        unsafe {
            let mut acc = [[[_mm256_setzero_ps(); 2]; B]; R];
            #[allow(clippy::needless_range_loop)]
            for kk in 0..t.k {
                for b in 0..B {
                    let wp = t.w.add(b * t.k * LANES + kk * LANES);
                    let (w0, w1) = (widen8::<HALF>(wp), widen8::<HALF>(wp.add(8)));
                    for (r, a) in acc.iter_mut().enumerate() {
                        let xv = _mm256_broadcast_ss(&*t.x.add(r * t.k + kk));
                        a[b][0] = _mm256_fmadd_ps(xv, w0, a[b][0]);
                        a[b][1] = _mm256_fmadd_ps(xv, w1, a[b][1]);
                    }
                }
            }
            for (r, a) in acc.iter().enumerate() {
                for (b, h) in a.iter().enumerate() {
                    let o = t.out.add(r * t.n + b * LANES);
                    let mut lanes = [0.0f32; LANES];
                    _mm256_storeu_ps(lanes.as_mut_ptr(), h[0]);
                    _mm256_storeu_ps(lanes.as_mut_ptr().add(8), h[1]);
                    store_cols(o, &lanes, if b + 1 == B { t.cols } else { LANES });
                }
            }
        }
    }

    /// AVX-512: `R` rows × `B` blocks, one 16-lane register each: `R · B` accumulators.
    #[inline(always)]
    unsafe fn tile16<const R: usize, const B: usize, const HALF: bool>(t: Tile) {
        unsafe {
            let mut acc = [[_mm512_setzero_ps(); B]; R];
            #[allow(clippy::needless_range_loop)]
            for kk in 0..t.k {
                for b in 0..B {
                    let wv = widen16::<HALF>(t.w.add(b * t.k * LANES + kk * LANES));
                    for (r, a) in acc.iter_mut().enumerate() {
                        let xv = _mm512_set1_ps(*t.x.add(r * t.k + kk));
                        a[b] = _mm512_fmadd_ps(xv, wv, a[b]);
                    }
                }
            }
            for (r, a) in acc.iter().enumerate() {
                for (b, v) in a.iter().enumerate() {
                    let o = t.out.add(r * t.n + b * LANES);
                    let cols = if b + 1 == B { t.cols } else { LANES };
                    let mask = if cols == LANES {
                        !0
                    } else {
                        ((1u32 << cols) - 1) as __mmask16
                    };
                    _mm512_mask_storeu_ps(o, mask, *v);
                }
            }
        }
    }

    /// The tile of rows `r..` and blocks `b..b + blocks`.
    #[inline(always)]
    fn tile(
        w: &CompactWeights,
        x: &[f32],
        out: &mut [f32],
        r: usize,
        b: usize,
        blocks: usize,
    ) -> Tile {
        let (k, n) = (w.k, w.n);
        let last = b + blocks - 1;
        // In bounds: the callers pass `r` < rows and `last` < the block count, and `product`
        // checked the slices' lengths (`wrapping_add` keeps this function safe to call).
        Tile {
            x: x.as_ptr().wrapping_add(r * k),
            w: w.blocks.as_ptr().wrapping_add(b * k * LANES),
            out: out.as_mut_ptr().wrapping_add(r * n + b * LANES),
            k,
            n,
            cols: LANES.min(n - last * LANES),
        }
    }

    /// The loop of [`product8`] and [`product16`]: column blocks outside, rows inside (a
    /// block stays in L1 while every row reads it). Four or more rows: one block at a time,
    /// the rows in groups of the sizes listed (then one by one). Fewer: one row, four blocks
    /// per call.
    macro_rules! tiles {
        ($kernel:ident, $half:ident, $w:expr, $x:expr, $rows:expr, $out:expr, [$($group:literal),*]) => {{
            let (w, x, rows, out) = ($w, $x, $rows, $out);
            let nb = w.n.div_ceil(LANES);
            let mut b = 0;
            while b < nb {
                if rows >= 4 {
                    let mut r = 0;
                    $(
                        while r + $group <= rows {
                            $kernel::<$group, 1, $half>(tile(w, x, out, r, b, 1));
                            r += $group;
                        }
                    )*
                    for r in r..rows {
                        $kernel::<1, 1, $half>(tile(w, x, out, r, b, 1));
                    }
                    b += 1;
                } else if b + 4 <= nb {
                    for r in 0..rows {
                        $kernel::<1, 4, $half>(tile(w, x, out, r, b, 4));
                    }
                    b += 4;
                } else {
                    for r in 0..rows {
                        $kernel::<1, 1, $half>(tile(w, x, out, r, b, 1));
                    }
                    b += 1;
                }
            }
        }};
    }

    /// Four rows per call (eight accumulators).
    #[target_feature(enable = "avx2,fma,f16c")]
    unsafe fn product8<const HALF: bool>(
        w: &CompactWeights,
        x: &[f32],
        rows: usize,
        out: &mut [f32],
    ) {
        unsafe { tiles!(tile8, HALF, w, x, rows, out, [4]) }
    }

    /// Sixteen rows per call (sixteen accumulators and one widened weight register for them:
    /// 18 of the 32 registers), then eight and four.
    #[target_feature(enable = "avx512f,avx2,fma,f16c")]
    unsafe fn product16<const HALF: bool>(
        w: &CompactWeights,
        x: &[f32],
        rows: usize,
        out: &mut [f32],
    ) {
        unsafe { tiles!(tile16, HALF, w, x, rows, out, [16, 8, 4]) }
    }

    #[target_feature(enable = "avx2,fma,f16c")]
    pub(super) unsafe fn product(w: &CompactWeights, x: &[f32], rows: usize, out: &mut [f32]) {
        unsafe {
            if w.format == WeightFormat::F16 {
                product8::<true>(w, x, rows, out)
            } else {
                product8::<false>(w, x, rows, out)
            }
        }
    }

    /// The portable ELU loop, vectorised for AVX-512 by the compiler.
    #[target_feature(enable = "avx512f,avx2,fma,f16c")]
    pub(super) fn elu_avx512(elu: &Elu, xs: &mut [f32]) {
        for x in xs {
            *x = elu.apply(*x);
        }
    }

    #[target_feature(enable = "avx512f,avx2,fma,f16c")]
    pub(super) unsafe fn product_avx512(
        w: &CompactWeights,
        x: &[f32],
        rows: usize,
        out: &mut [f32],
    ) {
        unsafe {
            if w.format == WeightFormat::F16 {
                product16::<true>(w, x, rows, out)
            } else {
                product16::<false>(w, x, rows, out)
            }
        }
    }
}

/// Where each axis of the output comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum OutAxis {
    /// The input's axis at this position.
    Input(usize),
    /// The weight's output axis (`n`).
    Columns,
    /// A unit axis the product adds.
    One,
}

/// `x · W` with `W` a [`CompactWeights`]: the input's elements, taken in memory order as
/// `rows × k`, times the weight, written as `rows × n` in the output's memory order.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct CompactProduct {
    weights: Arc<CompactWeights>,
    out_axes: TVec<OutAxis>,
    /// Added to every row (`n` values, as f32 bits: the op is `Hash`): the `Add` that
    /// followed the product, folded in.
    bias: Option<Arc<Vec<u32>>>,
    /// The ELU that followed (the product, or its folded bias), folded in: its `alpha` as f32
    /// bits. Applied to each output after the bias, as the ELU node did.
    elu: Option<u32>,
}

#[cfg(test)]
impl CompactProduct {
    /// Whether the `Add` after the product was folded in.
    pub fn has_bias(&self) -> bool {
        self.bias.is_some()
    }

    /// Whether the ELU after the product (or its bias) was folded in.
    pub fn has_elu(&self) -> bool {
        self.elu.is_some()
    }

    /// Where its weights are (graphs of one model share equal ones).
    pub fn weights_at(&self) -> *const CompactWeights {
        Arc::as_ptr(&self.weights)
    }
}

impl CompactProduct {
    /// The output's shape for an input of shape `input` (concrete or symbolic).
    fn output_shape<D: DimLike>(&self, input: &[D]) -> TVec<D> {
        self.out_axes
            .iter()
            .map(|a| match a {
                OutAxis::Input(p) => input[*p].clone(),
                OutAxis::Columns => D::from(self.weights.n),
                OutAxis::One => D::from(1),
            })
            .collect()
    }
}

impl Op for CompactProduct {
    fn name(&self) -> StaticName {
        "CompactProduct".into()
    }

    fn info(&self) -> TractResult<Vec<String>> {
        Ok(vec![format!("{:?}", self.weights)])
    }

    op_as_typed_op!();
}

impl EvalOp for CompactProduct {
    op_out_of_plan!();

    fn eval(&self, _ctx: &EvalContext, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        let x = &inputs[0];
        let (k, n) = (self.weights.k, self.weights.n);
        let len = x.len();
        ensure!(
            len.is_multiple_of(k),
            "CompactProduct: input of shape {:?} is not rows × {k}",
            x.shape()
        );
        let rows = len / k;
        let dims = self.output_shape(x.shape());
        let xv = x.try_as_plain_ram()?;
        let xs = xv.as_slice::<f32>()?;
        // SAFETY: f32 has no invalid bit patterns, and `product` writes every element.
        let mut out = unsafe { Tensor::uninitialized::<f32>(&dims)? };
        {
            let mut ov = out.try_as_plain_ram_mut()?;
            let os = ov.as_slice_mut::<f32>()?;
            ensure!(os.len() == rows * n, "CompactProduct: output {dims:?}");
            self.weights.product(xs, rows, os);
            let elu = self.elu.map(|a| Elu {
                alpha: f32::from_bits(a),
            });
            if let Some(bias) = &self.bias {
                for row in os.chunks_exact_mut(n) {
                    for (o, b) in row.iter_mut().zip(bias.iter()) {
                        *o += f32::from_bits(*b);
                    }
                }
            }
            if let Some(elu) = elu {
                elu.apply_in_place(os);
            }
        }
        Ok(tvec!(out.into_tvalue()))
    }
}

impl TypedOp for CompactProduct {
    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        Ok(tvec!(f32::fact(self.output_shape(&inputs[0].shape))))
    }

    fn cost(&self, inputs: &[&TypedFact]) -> TractResult<TVec<(Cost, TDim)>> {
        let rows = inputs[0].shape.volume() / self.weights.k;
        Ok(tvec!((
            Cost::FMA(f32::datum_type()),
            rows * (self.weights.k * self.weights.n)
        )))
    }

    as_op!();
}

/// The weight format of a model's graphs, and the compact weights packed so far: graphs loaded
/// through one store share equal matrices (the two plans of the step graph hold one copy).
#[derive(Debug)]
pub struct WeightStore {
    format: WeightFormat,
    packed: std::sync::Mutex<Vec<Arc<CompactWeights>>>,
}

impl WeightStore {
    pub fn new(format: WeightFormat) -> WeightStore {
        WeightStore {
            format,
            packed: std::sync::Mutex::new(Vec::new()),
        }
    }

    /// The stored copy of `w` if there is one (and `false`), else `w`, now stored (and `true`).
    fn share(&self, w: CompactWeights) -> (Arc<CompactWeights>, bool) {
        let mut packed = self.packed.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(have) = packed.iter().find(|p| ***p == w) {
            return (Arc::clone(have), false);
        }
        let w = Arc::new(w);
        packed.push(Arc::clone(&w));
        (w, true)
    }
}

/// What [`use_compact_weights`] did to one graph.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CompactReport {
    /// Products now reading compact weights.
    pub products: usize,
    /// Their weights' bytes as f32, and as packed (less those another graph of the model
    /// already holds).
    pub f32_bytes: usize,
    pub packed_bytes: usize,
    /// Products left f32 because a weight does not fit the format (f16's ±65504).
    pub kept_f32: usize,
}

/// Replaces every f32 `EinSum` of one computed input and one constant 2-D weight, whose
/// input reads as `rows × k` and whose output writes as `rows × n` in memory (unit axes
/// aside), by a [`CompactProduct`] in `format`. Other products are left to tract.
pub fn use_compact_weights(
    model: &mut TypedModel,
    store: &WeightStore,
) -> TractResult<CompactReport> {
    let format = store.format;
    let mut report = CompactReport::default();
    if format == WeightFormat::F32 {
        return Ok(report);
    }
    for id in model.eval_order()? {
        let node = model.node(id);
        let Some(einsum) = node.op_as::<EinSum>() else {
            continue;
        };
        if einsum.q_params.is_some()
            || einsum.operating_dt != f32::datum_type()
            || node.inputs.len() != 2
        {
            continue;
        }
        let facts: TVec<TypedFact> = model.node_input_facts(id)?.into_iter().cloned().collect();
        let Some(wi) = facts.iter().position(|f| f.konst.is_some()) else {
            continue;
        };
        let xi = 1 - wi;
        if facts[xi].konst.is_some()
            || facts.iter().any(|f| f.datum_type != f32::datum_type())
            || facts[wi].rank() != 2
        {
            continue;
        }
        let Some((out_axes, k_pos)) = plan_product(&einsum.axes, xi, wi, &facts[xi].shape)? else {
            continue;
        };
        let w = facts[wi].konst.clone().unwrap();
        let (d0, d1) = (w.shape()[0], w.shape()[1]);
        if d0 == 0 || d1 == 0 {
            continue;
        }
        let (k, n, k_stride, n_stride) = if k_pos == 0 {
            (d0, d1, d1, 1)
        } else {
            (d1, d0, 1, d1)
        };
        let wv = w.try_as_plain_ram()?;
        let values = wv.as_slice::<f32>()?;
        if !values.iter().all(|v| format.holds(*v)) {
            // Past f16's range (or not finite): this product stays f32.
            report.kept_f32 += 1;
            continue;
        }
        let (weights, new) = store.share(CompactWeights::pack(
            format, values, k, n, k_stride, n_stride,
        ));
        report.products += 1;
        report.f32_bytes += k * n * 4;
        if new {
            report.packed_bytes += weights.bytes();
        }
        let x = node.inputs[xi];
        let op = CompactProduct {
            weights,
            out_axes,
            bias: None,
            elu: None,
        };
        let patch = TypedModelPatch::replace_single_op(model, model.node(id), &[x], op)?;
        patch.apply(model)?;
    }
    fold_biases(model)?;
    fold_elus(model)?;
    Ok(report)
}

/// Folds into each [`CompactProduct`] the node that alone reads it: `fold` is given the
/// product and that reader's id, and returns the product doing the reader's work too (or
/// `None`), which then takes the reader's place, wired from the product's input.
fn fold_readers(
    model: &mut TypedModel,
    fold: impl Fn(&TypedModel, &CompactProduct, usize) -> TractResult<Option<CompactProduct>>,
) -> TractResult<()> {
    for id in model.eval_order()? {
        let node = model.node(id);
        let Some(product) = node.op_as::<CompactProduct>() else {
            continue;
        };
        if node.outputs[0].successors.len() != 1 || model.outputs.contains(&OutletId::new(id, 0)) {
            continue;
        }
        let reader = node.outputs[0].successors[0].node;
        let Some(op) = fold(model, product, reader)? else {
            continue;
        };
        let x = node.inputs[0];
        let patch = TypedModelPatch::replace_single_op(model, model.node(reader), &[x], op)?;
        patch.apply(model)?;
    }
    Ok(())
}

/// Folds an [`Elu`] that alone reads a [`CompactProduct`] (after [`fold_biases`]) into it: one
/// node and one pass over its output fewer, the same bits.
fn fold_elus(model: &mut TypedModel) -> TractResult<()> {
    use tract_onnx::tract_core::ops::element_wise::ElementWiseOp;
    fold_readers(model, |model, product, reader| {
        let elu = model
            .node(reader)
            .op_as::<ElementWiseOp>()
            .filter(|e| e.1.is_none())
            .and_then(|e| e.0.downcast_ref::<Elu>());
        Ok(match elu {
            Some(elu) if product.elu.is_none() => Some(CompactProduct {
                elu: Some(elu.alpha.to_bits()),
                ..product.clone()
            }),
            _ => None,
        })
    })
}

/// Folds a constant `Add` of `n` values along the columns, that alone reads a
/// [`CompactProduct`] (with no ELU folded yet), into it (tract's own products fuse theirs
/// the same way).
fn fold_biases(model: &mut TypedModel) -> TractResult<()> {
    use tract_onnx::tract_core::ops::binary::TypedBinOp;
    use tract_onnx::tract_core::ops::math::Add;
    fold_readers(model, |model, product, add_id| {
        let add = model.node(add_id);
        let is_add = add
            .op_as::<TypedBinOp>()
            .is_some_and(|bin| bin.0.is::<Add>() && add.inputs.len() == 2);
        if !is_add || product.bias.is_some() || product.elu.is_some() {
            return Ok(None);
        }
        let facts = model.node_input_facts(add_id)?;
        let Some(ci) = facts.iter().position(|f| f.konst.is_some()) else {
            return Ok(None);
        };
        if facts[1 - ci].konst.is_some() {
            return Ok(None);
        }
        let c = facts[ci].konst.clone().unwrap();
        let n = product.weights.n;
        let out_rank = product.out_axes.len();
        let Some(cols) = product.out_axes.iter().position(|a| *a == OutAxis::Columns) else {
            return Ok(None);
        };
        // Broadcast right-aligned: the constant must be 1 everywhere but the column axis.
        let shape = c.shape();
        let fits = c.datum_type() == f32::datum_type()
            && shape.len() <= out_rank
            && c.len() == n
            && shape.iter().enumerate().all(|(i, &d)| {
                let axis = out_rank - shape.len() + i;
                d == if axis == cols { n } else { 1 }
            });
        if !fits {
            return Ok(None);
        }
        let cv = c.try_as_plain_ram()?;
        let bias: Vec<u32> = cv.as_slice::<f32>()?.iter().map(|b| b.to_bits()).collect();
        Ok(Some(CompactProduct {
            bias: Some(Arc::new(bias)),
            ..product.clone()
        }))
    })
}

/// The output axes of `axes` as a [`CompactProduct`], and the weight's contraction-axis
/// position (0 or 1), or `None` where the product is not `rows × k` times `k × n` in memory.
fn plan_product(
    axes: &tract_onnx::tract_core::axes::AxesMapping,
    xi: usize,
    wi: usize,
    x_shape: &ShapeFact,
) -> TractResult<Option<(TVec<OutAxis>, usize)>> {
    let unit = |p: usize| x_shape[p] == 1.to_dim();
    let (mut k_axis, mut n_axis) = (None, None);
    for a in axes.iter_all_axes() {
        let (inx, inw, out) = (&a.inputs[xi], &a.inputs[wi], &a.outputs[0]);
        if inx.len() > 1 || inw.len() > 1 || out.len() > 1 {
            return Ok(None);
        }
        match (inx.first(), inw.first(), out.first()) {
            (Some(&px), Some(&pw), None) if k_axis.is_none() => k_axis = Some((px, pw)),
            (None, Some(&pw), Some(&po)) if n_axis.is_none() => n_axis = Some((pw, po)),
            (Some(_), None, Some(_)) => {}
            // Unit axes summed away (input only) or added (output only).
            (Some(&px), None, None) if unit(px) => {}
            (None, None, Some(_)) => {}
            _ => return Ok(None),
        }
    }
    let (Some((kx, kw)), Some((_nw, no))) = (k_axis, n_axis) else {
        return Ok(None);
    };
    // In memory the input must be `rows × k`: k last among its non-unit axes.
    let x_rank = x_shape.len();
    if ((kx + 1)..x_rank).any(|p| !unit(p)) {
        return Ok(None);
    }
    // Build the output axes; the kept input axes must keep their order, `n` last among the
    // non-unit ones.
    let out_rank = axes.rank(InOut::Out(0));
    let mut out_axes: TVec<OutAxis> = tvec![OutAxis::One; out_rank];
    for a in axes.iter_all_axes() {
        if let Some(&po) = a.outputs[0].first() {
            out_axes[po] = match a.inputs[xi].first() {
                Some(&px) => OutAxis::Input(px),
                None if po == no => OutAxis::Columns,
                None => OutAxis::One,
            };
        }
    }
    let mut last_input = None;
    for (po, a) in out_axes.iter().enumerate() {
        match *a {
            OutAxis::Input(px) if !unit(px) => {
                if po > no || last_input.is_some_and(|l| l > px) {
                    return Ok(None);
                }
                last_input = Some(px);
            }
            _ => {}
        }
    }
    Ok(Some((out_axes, kw)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn val(i: usize) -> f32 {
        ((i * 7919) % 101) as f32 * 0.02 - 1.0
    }

    /// Both formats and every kernel this CPU has against f64 sums of the rounded weights,
    /// with `k` and `n` off the 4 and 16 multiples and row counts around the 16-, 8-, 4- and
    /// one-row kernels.
    #[test]
    fn products_match_sums_of_the_rounded_weights() {
        // A small shape, and one with the step's longest `k` (596) and more.
        for (k, n) in [(37usize, 19usize), (600, 33)] {
            products_match(k, n);
        }
    }

    fn products_match(k: usize, n: usize) {
        let w: Vec<f32> = (0..k * n).map(val).collect(); // [n][k], as `x · Wᵀ` stores it
        for format in [WeightFormat::F16, WeightFormat::Bf16] {
            let cw = CompactWeights::pack(format, &w, k, n, 1, k);
            let widen = |x: f32| match format {
                WeightFormat::F16 => f16::from_f32(x).to_f32(),
                _ => half::bf16::from_f32(x).to_f32(),
            };
            for rows in [1usize, 2, 3, 5, 8, 13, 17, 29] {
                let x: Vec<f32> = (0..rows * k).map(|i| val(i + 5000)).collect();
                let mut first: Option<Vec<f32>> = None;
                for kernel in Kernel::ALL.into_iter().filter(|k| k.is_available()) {
                    let mut got = vec![f32::NAN; rows * n];
                    cw.product_with(kernel, &x, rows, &mut got);
                    for r in 0..rows {
                        for j in 0..n {
                            let want: f64 = (0..k)
                                .map(|p| x[r * k + p] as f64 * widen(w[j * k + p]) as f64)
                                .sum();
                            let got = got[r * n + j];
                            assert!(
                                (got as f64 - want).abs() < 1e-6 * k as f64,
                                "{format} {kernel:?} rows {rows} ({r}, {j}): {got} vs {want}"
                            );
                        }
                        // Each row is the same bits as that row alone.
                        let mut one = vec![0.0; n];
                        cw.product_with(kernel, &x[r * k..], 1, &mut one);
                        assert_eq!(
                            &got[r * n..(r + 1) * n],
                            &one[..],
                            "{format} {kernel:?} {rows}"
                        );
                    }
                    // Every kernel gives the same bits: one FMA chain per output, in order.
                    match &first {
                        Some(f) => assert_eq!(f, &got, "{format} {kernel:?} rows {rows}"),
                        None => first = Some(got),
                    }
                }
            }
        }
    }

    #[test]
    fn rounding_is_to_nearest_and_f16_saturates() {
        assert_eq!(WeightFormat::Bf16.encode(1.0), 0x3f80);
        // 1 + 2⁻⁸ is halfway between two bf16 values: ties go to the even one, 1.0.
        assert_eq!(WeightFormat::Bf16.encode(1.0 + 1.0 / 256.0), 0x3f80);
        assert_eq!(WeightFormat::F16.encode(1.0), 0x3c00);
        assert_eq!(WeightFormat::F16.encode(1e6), 0x7c00);
        assert!(WeightFormat::F16.holds(-65504.0) && !WeightFormat::F16.holds(7e4));
        assert!(WeightFormat::Bf16.holds(1e30) && !WeightFormat::Bf16.holds(f32::NAN));
        for f in WeightFormat::ALL {
            assert_eq!(WeightFormat::from_name(f.name()), Some(f));
        }
    }

    /// The AVX-512 ELU loop gives the portable loop's bits: special values, every
    /// exponent (random bit patterns), lengths around the 16 lanes.
    #[test]
    fn the_vectorised_elu_gives_the_scalar_bits() {
        let mut xs: Vec<f32> = vec![
            f32::NAN,
            -0.0,
            0.0,
            f32::INFINITY,
            f32::NEG_INFINITY,
            -87.0,
            -87.5,
            -1e-40,
            1e-40,
            -1e30,
            -f32::MIN_POSITIVE,
        ];
        xs.extend((0..100_000u32).map(|i| f32::from_bits(i.wrapping_mul(2_654_435_761))));
        xs.extend((0..2000).map(|i| (i as f32 - 1500.0) * 0.01));
        for alpha in [1.0f32, 0.3] {
            let elu = Elu { alpha };
            for len in [0usize, 1, 15, 16, 17, 33, xs.len()] {
                let mut want = xs[..len].to_vec();
                elu_portable(&elu, &mut want);
                let mut got = xs[..len].to_vec();
                elu_in_place(&elu, &mut got);
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&got), bits(&want), "alpha {alpha}, {len} values");
            }
        }
    }

    /// `x · Wᵀ + b`, then ELU: the bias and the ELU fold into the product, with the bits of
    /// the product, the bias `Add` and the ELU node run apart.
    #[test]
    fn bias_and_elu_fold_into_the_product_with_the_same_bits() {
        use tract_onnx::tract_core::ops::element_wise::ElementWiseOp;
        use tract_onnx::tract_core::ops::math::add;
        let (rows, k, n) = (19usize, 40usize, 37usize);
        let graph = || -> TypedModel {
            let mut m = TypedModel::default();
            let x = m.add_source("x", f32::fact([rows, k])).unwrap();
            let wv: Vec<f32> = (0..n * k).map(val).collect();
            let w = m
                .add_const("w", tensor1(&wv).into_shape(&[n, k]).unwrap())
                .unwrap();
            let bv: Vec<f32> = (0..n).map(|i| val(i + 77)).collect();
            let b = m
                .add_const("b", tensor1(&bv).into_shape(&[1, n]).unwrap())
                .unwrap();
            let axes: tract_onnx::tract_core::axes::AxesMapping = "mk,nk->mn".parse().unwrap();
            let y = m
                .wire_node("mm", EinSum::new(axes, f32::datum_type()), &[x, w])
                .unwrap()[0];
            let z = m.wire_node("bias", add(), &[y, b]).unwrap()[0];
            let elu = ElementWiseOp(Box::new(Elu { alpha: 0.7 }), None);
            let e = m.wire_node("elu", elu, &[z]).unwrap()[0];
            m.select_output_outlets(&[e]).unwrap();
            m
        };
        let input: Vec<f32> = (0..rows * k).map(|i| val(i + 300) * 3.0).collect();
        let run = |m: &TypedModel| -> Vec<u32> {
            let x = tensor1(&input).into_shape(&[rows, k]).unwrap();
            let out = m
                .clone()
                .into_runnable()
                .unwrap()
                .run(tvec!(x.into_tvalue()))
                .unwrap();
            let v = out[0].try_as_plain_ram().unwrap();
            v.as_slice::<f32>()
                .unwrap()
                .iter()
                .map(|x| x.to_bits())
                .collect()
        };
        for format in [WeightFormat::F16, WeightFormat::Bf16] {
            let mut m = graph();
            use_compact_weights(&mut m, &WeightStore::new(format)).unwrap();
            let ops = super::super::ops::op_names(&m);
            assert_eq!(ops, ["Source", "CompactProduct"], "{format}");
            let id = m.eval_order().unwrap()[1];
            let p = m.node(id).op_as::<CompactProduct>().unwrap();
            assert!(p.has_bias() && p.has_elu(), "{format}");
            // The same product unfused: bias and ELU as tract nodes after it.
            let mut apart = graph();
            for id in apart.eval_order().unwrap() {
                if apart.node(id).op_is::<EinSum>() {
                    let op = CompactProduct {
                        bias: None,
                        elu: None,
                        ..p.clone()
                    };
                    let x = apart.node(id).inputs[0];
                    let patch =
                        TypedModelPatch::replace_single_op(&apart, apart.node(id), &[x], op)
                            .unwrap();
                    patch.apply(&mut apart).unwrap();
                }
            }
            let ops = super::super::ops::op_names(&apart);
            assert!(
                ops.iter().any(|o| o == "Elu") && ops.iter().any(|o| o == "Add"),
                "{format}: {ops:?}"
            );
            let fused = run(&m);
            assert!(
                fused.iter().any(|b| (f32::from_bits(*b)) < 0.0),
                "some outputs go through the ELU's negative side"
            );
            assert_eq!(fused, run(&apart), "{format}");
        }
    }

    /// `x · Wᵀ + b` as tract computes it, against the rewritten graph (one `CompactProduct`,
    /// the bias folded in); a weight past f16's range keeps the product f32 in f16 only.
    #[test]
    fn the_rewrite_matches_tracts_product_and_keeps_out_of_range_weights() {
        use tract_onnx::tract_core::ops::math::add;
        let (rows, k, n) = (5usize, 40usize, 21usize);
        let graph = |big: bool| -> TypedModel {
            let mut m = TypedModel::default();
            let x = m.add_source("x", f32::fact([rows, k])).unwrap();
            let mut wv: Vec<f32> = (0..n * k).map(val).collect();
            if big {
                wv[7] = 1e5;
            }
            let w = m
                .add_const("w", tensor1(&wv).into_shape(&[n, k]).unwrap())
                .unwrap();
            let b = m
                .add_const(
                    "b",
                    tensor1(&(0..n).map(|i| val(i + 77)).collect::<Vec<_>>())
                        .into_shape(&[1, n])
                        .unwrap(),
                )
                .unwrap();
            let axes: tract_onnx::tract_core::axes::AxesMapping = "mk,nk->mn".parse().unwrap();
            let y = m
                .wire_node("mm", EinSum::new(axes, f32::datum_type()), &[x, w])
                .unwrap()[0];
            let z = m.wire_node("bias", add(), &[y, b]).unwrap()[0];
            m.select_output_outlets(&[z]).unwrap();
            m
        };
        let input: Vec<f32> = (0..rows * k).map(|i| val(i + 300)).collect();
        let run = |m: TypedModel| -> Vec<f32> {
            let x = tensor1(&input).into_shape(&[rows, k]).unwrap();
            let out = m
                .into_runnable()
                .unwrap()
                .run(tvec!(x.into_tvalue()))
                .unwrap();
            out[0]
                .try_as_plain_ram()
                .unwrap()
                .as_slice::<f32>()
                .unwrap()
                .to_vec()
        };
        let want = run(graph(false));
        for format in [WeightFormat::F16, WeightFormat::Bf16] {
            let mut m = graph(false);
            let report = use_compact_weights(&mut m, &WeightStore::new(format)).unwrap();
            assert_eq!((report.products, report.kept_f32), (1, 0), "{format}");
            let ops = super::super::ops::op_names(&m);
            assert_eq!(
                ops,
                ["Source", "CompactProduct"],
                "{format}: the bias is folded"
            );
            let got = run(m);
            let tol = if format == WeightFormat::F16 {
                2e-3
            } else {
                2e-2
            };
            for (g, w) in got.iter().zip(&want) {
                assert!((g - w).abs() < tol, "{format}: {g} vs {w}");
            }
            let mut m = graph(true);
            let report = use_compact_weights(&mut m, &WeightStore::new(format)).unwrap();
            let kept = format == WeightFormat::F16;
            assert_eq!(
                (report.products, report.kept_f32),
                (usize::from(!kept), usize::from(kept))
            );
        }
    }
}
