//! ELU with a one-pass backward, as a candle custom op.
//!
//! candle's own ELU backward builds about ten full-size temporaries (masks,
//! casts, products); this one reads the saved output y once:
//! dELU/dx = 1 where x > 0, else y + α (= α eˣ), so no exp is recomputed.

use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Shape, Tensor};

use crate::error::Result;

fn contiguous<'a, T>(v: &'a [T], l: &Layout, op: &str) -> candle_core::Result<&'a [T]> {
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&v[a..b]),
        None => candle_core::bail!("{op}: needs a contiguous input"),
    }
}

struct Elu(f64);

impl CustomOp1 for Elu {
    fn name(&self) -> &'static str {
        "pdw-elu"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let a = self.0;
        let out = match s {
            CpuStorage::F32(v) => {
                let a = a as f32;
                CpuStorage::F32(
                    contiguous(v, l, "elu")?
                        .iter()
                        .map(|&x| if x > 0.0 { x } else { a * (x.exp() - 1.0) })
                        .collect(),
                )
            }
            CpuStorage::F64(v) => CpuStorage::F64(
                contiguous(v, l, "elu")?
                    .iter()
                    .map(|&x| if x > 0.0 { x } else { a * (x.exp() - 1.0) })
                    .collect(),
            ),
            _ => candle_core::bail!("elu: f32 or f64 only"),
        };
        Ok((out, l.shape().clone()))
    }

    fn bwd(
        &self,
        _arg: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        let g = grad.contiguous()?;
        Ok(Some(res.apply_op2_no_bwd(&g, &EluGrad(self.0))?))
    }
}

/// grad · dELU, from the saved output: 1 where y > 0, else y + α.
struct EluGrad(f64);

impl CustomOp2 for EluGrad {
    fn name(&self) -> &'static str {
        "pdw-elu-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let a = self.0;
        let out = match (s1, s2) {
            (CpuStorage::F32(y), CpuStorage::F32(g)) => {
                let a = a as f32;
                let (y, g) = (
                    contiguous(y, l1, "elu-grad")?,
                    contiguous(g, l2, "elu-grad")?,
                );
                CpuStorage::F32(
                    y.iter()
                        .zip(g)
                        .map(|(&y, &g)| if y > 0.0 { g } else { g * (y + a) })
                        .collect(),
                )
            }
            (CpuStorage::F64(y), CpuStorage::F64(g)) => {
                let (y, g) = (
                    contiguous(y, l1, "elu-grad")?,
                    contiguous(g, l2, "elu-grad")?,
                );
                CpuStorage::F64(
                    y.iter()
                        .zip(g)
                        .map(|(&y, &g)| if y > 0.0 { g } else { g * (y + a) })
                        .collect(),
                )
            }
            _ => candle_core::bail!("elu-grad: matching f32 or f64 inputs only"),
        };
        Ok((out, l1.shape().clone()))
    }
}

/// ELU(α) of `x` with the one-pass backward.
pub fn elu(x: &Tensor, alpha: f64) -> Result<Tensor> {
    Ok(x.contiguous()?.apply_op1(Elu(alpha))?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    #[test]
    fn matches_candle_elu_and_its_gradient() {
        let x = Var::from_vec(vec![-2.0f64, -0.5, 0.0, 0.3, 1.5, -1e-3], 6, &Device::Cpu).unwrap();
        let w = Tensor::from_vec(vec![1.0f64, 2.0, 3.0, 4.0, 5.0, 6.0], 6, &Device::Cpu).unwrap();
        let ours = elu(x.as_tensor(), 1.0).unwrap();
        let theirs = x.as_tensor().elu(1.0).unwrap();
        assert_eq!(
            ours.to_vec1::<f64>().unwrap(),
            theirs.to_vec1::<f64>().unwrap()
        );
        let g1 = ours.mul(&w).unwrap().sum_all().unwrap().backward().unwrap();
        let g2 = theirs
            .mul(&w)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let a = g1.get(x.as_tensor()).unwrap().to_vec1::<f64>().unwrap();
        let b = g2.get(x.as_tensor()).unwrap().to_vec1::<f64>().unwrap();
        for (p, q) in a.iter().zip(&b) {
            assert!((p - q).abs() < 1e-12, "{a:?} vs {b:?}");
        }
    }
}
