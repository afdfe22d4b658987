//! The float operations the hand-written kernels (`fused`, `lstm_op`) need,
//! for f32 and f64.
//!
//! For f32, `exp`, `sigmoid` and `tanh` are computed here rather than by
//! libm: glibc's `tanhf` (through `expm1f`) took a fifth of the LSTM
//! update's time, one call per element. These are plain arithmetic and
//! bit operations, so loops over them vectorise. `exp` is Cephes' `expf`
//! polynomial after range reduction; `tanh` uses its odd Taylor series
//! below |x| = 1/4, where 1 − 2/(1 + e²ˣ) would lose digits. Largest
//! relative errors against f64 over the normal range: exp 8e-8 (under one
//! ulp), sigmoid 1.5e-7, tanh 5e-7 (the test allows 3e-7, 1e-6, 1e-6).
//! f64 (used by the gradient checks) keeps the standard library's
//! functions.
//!
//! [`with_avx2!`] compiles a kernel twice, for baseline x86-64 and for
//! AVX2 + FMA, and picks at run time: the kernels' loops then run 8 lanes
//! wide where the CPU allows (the workspace builds for baseline x86-64).

/// Defines `$name`, which calls the `#[inline(always)]` kernel `$body`
/// compiled for AVX2 and FMA where the CPU has them (std detects them once
/// and caches the answer), and for baseline x86-64 elsewhere.
macro_rules! with_avx2 {
    ($(#[$m:meta])* $vis:vis fn $name:ident<T: Float>($($a:ident: $t:ty),* $(,)?) => $body:ident) => {
        $(#[$m])*
        $vis fn $name<T: Float>($($a: $t),*) {
            #[cfg(target_arch = "x86_64")]
            {
                if std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
                {
                    #[target_feature(enable = "avx2,fma")]
                    fn wide<T: Float>($($a: $t),*) {
                        $body($($a),*)
                    }
                    // SAFETY: the CPU has the features `wide` is compiled for.
                    return unsafe { wide($($a),*) };
                }
            }
            $body($($a),*)
        }
    };
}
pub(crate) use with_avx2;

/// Arithmetic of the two element types.
pub trait Float:
    Copy
    + PartialOrd
    + std::ops::Add<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Div<Output = Self>
    + std::ops::MulAssign
{
    /// 0.
    const ZERO: Self;
    /// 1.
    const ONE: Self;
    /// eˣ.
    fn exp(self) -> Self;
    /// 1 / (1 + e⁻ˣ).
    fn sigmoid(self) -> Self;
    /// tanh x.
    fn tanh(self) -> Self;
    /// The nearest value of this type.
    fn from_f64(x: f64) -> Self;
    /// The value as f64 (exact).
    fn to_f64(self) -> f64;
}

/// eˣ for f32 without a libm call; 0 below −87.3 (where eˣ is subnormal)
/// and inf above 88.7.
#[inline(always)]
fn exp_f32(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    // ln 2 split in two so that n·ln2 is exact in the first part.
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // 1.5·2²³: adding it rounds to an integer in the low mantissa bits.
    const SHIFTER: f32 = 12_582_912.0;
    let x = x.clamp(-87.3, 88.7);
    let shifted = x * LOG2E + SHIFTER;
    let n = shifted - SHIFTER;
    let r = x - n * LN2_HI - n * LN2_LO;
    let mut p = 1.987_569_2e-4_f32;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_5e-1;
    p = p * r + 0.5;
    let er = p * r * r + r + 1.0;
    // 2ⁿ from n's integer bits (n + 127 in the exponent field).
    let ni = (shifted.to_bits() as i32).wrapping_sub(SHIFTER.to_bits() as i32);
    // n + 127 reaches 255 only at the upper clamp, where e^88.7 overflows
    // f32 anyway; halve the scale there so that it stays finite until then.
    let big = ni > 127;
    let scale = f32::from_bits(((ni - big as i32 + 127) as u32) << 23);
    let y = er * scale * if big { 2.0 } else { 1.0 };
    if x <= -87.3 { 0.0 } else { y }
}

impl Float for f32 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    #[inline(always)]
    fn exp(self) -> Self {
        exp_f32(self)
    }
    #[inline(always)]
    fn sigmoid(self) -> Self {
        1.0 / (1.0 + exp_f32(-self))
    }
    #[inline(always)]
    fn tanh(self) -> Self {
        let x2 = self * self;
        // x − x³/3 + 2x⁵/15 − 17x⁷/315 + 62x⁹/2835: the next term is below
        // 1e-8·|x| for |x| < 1/4.
        let series = self
            * (1.0
                + x2 * (-1.0 / 3.0
                    + x2 * (2.0 / 15.0 + x2 * (-17.0 / 315.0 + x2 * (62.0 / 2835.0)))));
        let full = 1.0 - 2.0 / (1.0 + exp_f32(2.0 * self));
        if self.abs() < 0.25 { series } else { full }
    }
    fn from_f64(x: f64) -> Self {
        x as f32
    }
    fn to_f64(self) -> f64 {
        self as f64
    }
}

impl Float for f64 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    fn exp(self) -> Self {
        f64::exp(self)
    }
    fn sigmoid(self) -> Self {
        1.0 / (1.0 + f64::exp(-self))
    }
    fn tanh(self) -> Self {
        f64::tanh(self)
    }
    fn from_f64(x: f64) -> Self {
        x
    }
    fn to_f64(self) -> f64 {
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every f32 kernel function against f64 libm over a dense grid.
    #[test]
    fn f32_functions_match_libm() {
        let mut worst = [0.0f64; 3];
        let mut x = -90.0f64;
        while x <= 90.0 {
            let xf = x as f32;
            let xd = xf as f64;
            let rel = |got: f32, want: f64| {
                if want == 0.0 {
                    got.abs() as f64
                } else {
                    ((got as f64 - want) / want).abs()
                }
            };
            if (-87.0..88.0).contains(&xd) {
                worst[0] = worst[0].max(rel(Float::exp(xf), xd.exp()));
            }
            // Below −87 both are subnormal (< 1.2e-38): compare absolutely there.
            let sig = 1.0 / (1.0 + (-xd).exp());
            if xd > -87.0 {
                worst[1] = worst[1].max(rel(Float::sigmoid(xf), sig));
            } else {
                assert!((Float::sigmoid(xf) as f64 - sig).abs() < 1e-37);
            }
            worst[2] = worst[2].max(rel(Float::tanh(xf), xd.tanh()));
            // Dense near zero, where tanh and the series switch.
            x += if x.abs() < 1.0 { 1.1e-4 } else { 3.7e-3 };
        }
        assert!(worst[0] < 3e-7, "exp: {}", worst[0]);
        assert!(worst[1] < 1e-6, "sigmoid: {}", worst[1]);
        assert!(worst[2] < 1e-6, "tanh: {}", worst[2]);
        assert_eq!(Float::exp(-200.0f32), 0.0);
        assert!(Float::sigmoid(-200.0f32) < 1e-37);
        assert_eq!(Float::sigmoid(200.0f32), 1.0);
        assert_eq!(Float::tanh(200.0f32), 1.0);
        assert_eq!(Float::tanh(-200.0f32), -1.0);
        assert_eq!(Float::tanh(0.0f32), 0.0);
    }
}
