//! Fused layer ops as candle custom ops: bias + ELU in one pass forward and
//! one pass backward.
//!
//! candle's own ELU backward builds about ten full-size temporaries (masks,
//! casts, products) and its broadcast bias add another reduction pass; here
//! the backward reads the saved output y once: dELU/dx = 1 where x > 0, else
//! y + α (= α eˣ), so no exp is recomputed, and the bias gradient is the
//! column sum of the same product.

use candle_core::{CpuStorage, CustomOp2, Layout, Shape, Tensor};

use crate::error::Result;

fn contiguous<'a, T>(v: &'a [T], l: &Layout, op: &str) -> candle_core::Result<&'a [T]> {
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&v[a..b]),
        None => candle_core::bail!("{op}: needs a contiguous input"),
    }
}

/// y = act(z + b) for z [rows, n] and b [n]; `alpha` None means no activation.
struct BiasAct(Option<f64>);

fn bias_act_fwd<T: num_like::Float>(z: &[T], b: &[T], alpha: Option<f64>) -> Vec<T> {
    let n = b.len();
    let mut out = Vec::with_capacity(z.len());
    match alpha {
        None => out.extend(z.iter().enumerate().map(|(i, &x)| x + b[i % n])),
        Some(a) => {
            let a = T::from_f64(a);
            for row in z.chunks_exact(n) {
                out.extend(row.iter().zip(b).map(|(&x, &bb)| {
                    let v = x + bb;
                    if v > T::ZERO {
                        v
                    } else {
                        a * (v.exp() - T::ONE)
                    }
                }));
            }
        }
    }
    out
}

/// (dz, db) for y = act(z + b), from y and dy.
fn bias_act_bwd<T: num_like::Float>(
    y: &[T],
    g: &[T],
    n: usize,
    alpha: Option<f64>,
) -> (Vec<T>, Vec<T>) {
    let dz: Vec<T> = match alpha {
        None => g.to_vec(),
        Some(a) => {
            let a = T::from_f64(a);
            y.iter()
                .zip(g)
                .map(|(&y, &g)| if y > T::ZERO { g } else { g * (y + a) })
                .collect()
        }
    };
    let mut db = vec![T::ZERO; n];
    for row in dz.chunks_exact(n) {
        for (d, &x) in db.iter_mut().zip(row) {
            *d = *d + x;
        }
    }
    (dz, db)
}

mod num_like {
    /// The float operations the fused kernels need, for f32 and f64.
    pub trait Float:
        Copy
        + PartialOrd
        + std::ops::Add<Output = Self>
        + std::ops::Mul<Output = Self>
        + std::ops::Sub<Output = Self>
    {
        const ZERO: Self;
        const ONE: Self;
        fn exp(self) -> Self;
        fn from_f64(x: f64) -> Self;
    }
    impl Float for f32 {
        const ZERO: Self = 0.0;
        const ONE: Self = 1.0;
        fn exp(self) -> Self {
            f32::exp(self)
        }
        fn from_f64(x: f64) -> Self {
            x as f32
        }
    }
    impl Float for f64 {
        const ZERO: Self = 0.0;
        const ONE: Self = 1.0;
        fn exp(self) -> Self {
            f64::exp(self)
        }
        fn from_f64(x: f64) -> Self {
            x
        }
    }
}

impl CustomOp2 for BiasAct {
    fn name(&self) -> &'static str {
        "pdw-bias-act"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (rows_n, n) = l1.shape().dims2()?;
        if l2.shape().dims1()? != n {
            candle_core::bail!("bias-act: bias of {} for {rows_n}×{n}", l2.shape().dims1()?);
        }
        let out = match (s1, s2) {
            (CpuStorage::F32(z), CpuStorage::F32(b)) => CpuStorage::F32(bias_act_fwd(
                contiguous(z, l1, "bias-act")?,
                contiguous(b, l2, "bias-act")?,
                self.0,
            )),
            (CpuStorage::F64(z), CpuStorage::F64(b)) => CpuStorage::F64(bias_act_fwd(
                contiguous(z, l1, "bias-act")?,
                contiguous(b, l2, "bias-act")?,
                self.0,
            )),
            _ => candle_core::bail!("bias-act: matching f32 or f64 inputs only"),
        };
        Ok((out, l1.shape().clone()))
    }

    fn bwd(
        &self,
        _z: &Tensor,
        b: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let g = grad.contiguous()?;
        let (rows, n) = res.dims2()?;
        let dev = res.device();
        let (dz, db) = match res.dtype() {
            candle_core::DType::F64 => {
                let (dz, db) = bias_act_bwd(
                    &res.flatten_all()?.to_vec1::<f64>()?,
                    &g.flatten_all()?.to_vec1::<f64>()?,
                    n,
                    self.0,
                );
                (
                    Tensor::from_vec(dz, (rows, n), dev)?,
                    Tensor::from_vec(db, n, dev)?,
                )
            }
            _ => {
                let (dz, db) = bias_act_bwd(
                    &res.flatten_all()?.to_vec1::<f32>()?,
                    &g.flatten_all()?.to_vec1::<f32>()?,
                    n,
                    self.0,
                );
                (
                    Tensor::from_vec(dz, (rows, n), dev)?,
                    Tensor::from_vec(db, n, dev)?,
                )
            }
        };
        Ok((Some(dz), Some(db.to_dtype(b.dtype())?)))
    }
}

/// act(z + b) with z [rows, n], b [n]: ELU(α) if `alpha` is given, else
/// the plain bias add, forward and backward each in one pass.
pub fn bias_act(z: &Tensor, b: &Tensor, alpha: Option<f64>) -> Result<Tensor> {
    Ok(z.contiguous()?
        .apply_op2(&b.contiguous()?, BiasAct(alpha))?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    #[test]
    fn bias_act_matches_candle_ops_and_gradients() {
        let dev = Device::Cpu;
        let z = Var::from_vec(vec![-2.0f64, -0.5, 0.1, 0.3, 1.5, -1e-3], (3, 2), &dev).unwrap();
        let b = Var::from_vec(vec![0.2f64, -0.4], 2, &dev).unwrap();
        let w = Tensor::from_vec(vec![1.0f64, 2.0, 3.0, 4.0, 5.0, 6.0], (3, 2), &dev).unwrap();
        for alpha in [None, Some(1.0)] {
            let ours = bias_act(z.as_tensor(), b.as_tensor(), alpha).unwrap();
            let pre = z.as_tensor().broadcast_add(b.as_tensor()).unwrap();
            let theirs = match alpha {
                Some(a) => pre.elu(a).unwrap(),
                None => pre,
            };
            let close = |p: &Tensor, q: &Tensor| {
                let (p, q) = (
                    p.flatten_all().unwrap().to_vec1::<f64>().unwrap(),
                    q.flatten_all().unwrap().to_vec1::<f64>().unwrap(),
                );
                p.iter().zip(&q).all(|(a, b)| (a - b).abs() < 1e-12)
            };
            assert!(close(&ours, &theirs));
            let g1 = ours.mul(&w).unwrap().sum_all().unwrap().backward().unwrap();
            let g2 = theirs
                .mul(&w)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            for v in [&z, &b] {
                assert!(
                    close(
                        g1.get(v.as_tensor()).unwrap(),
                        g2.get(v.as_tensor()).unwrap()
                    ),
                    "{alpha:?}"
                );
            }
        }
    }
}
