//! A fused linear layer as a candle custom op: y = act(x W + b) with
//! act ELU or none, forward in one product and one pass, backward by hand.
//!
//! Built from candle's ops, a layer's backward spent as much again as its
//! products outside them: candle's ELU backward builds about ten full-size
//! temporaries, every gradient is first added to a zero tensor, and the
//! product's backward forms the input's gradient x̄ = ȳ Wᵀ even where x
//! is the observation, which needs none. For the first layer (480 → 512,
//! 60 % of the MLP's multiply-adds) that was a fifth of all the update's
//! matrix work. Here the backward reads the saved output y once (dELU/dz =
//! 1 where z > 0, else y + α = α eᶻ, so no exp is recomputed), forms dW and
//! db from the same product, and x̄ only when x is tracked by the graph.

use candle_core::{CpuStorage, CustomOp3, DType, Layout, Shape, Tensor};

use crate::cpu::{Elem, cpu_storage, matmul_into, slice};
use crate::error::Result;
use crate::float::{Float, with_avx2};

#[inline(always)]
fn bias_act_rows<T: Float>(out: &mut [T], b: &[T], alpha: Option<T>) {
    for row in out.chunks_exact_mut(b.len()) {
        match alpha {
            None => {
                for (x, &bb) in row.iter_mut().zip(b) {
                    *x = *x + bb;
                }
            }
            Some(a) => {
                for (x, &bb) in row.iter_mut().zip(b) {
                    let v = *x + bb;
                    // Both branches computed and one selected, so the loop vectorises.
                    let neg = if v > T::ZERO { T::ZERO } else { v };
                    let elu = a * (neg.exp() - T::ONE);
                    *x = if v > T::ZERO { v } else { elu };
                }
            }
        }
    }
}

with_avx2!(
    /// `out` [rows, n] ← act(out + b), in place.
    fn bias_act_in_place<T: Float>(out: &mut [T], b: &[T], alpha: Option<T>) => bias_act_rows
);

#[inline(always)]
fn bias_act_grad_rows<T: Float>(y: &[T], dz: &mut [T], db: &mut [T], alpha: Option<T>) {
    let n = db.len();
    for (yr, dr) in y.chunks_exact(n).zip(dz.chunks_exact_mut(n)) {
        if let Some(a) = alpha {
            for (d, &y) in dr.iter_mut().zip(yr) {
                let scaled = *d * (y + a);
                *d = if y > T::ZERO { *d } else { scaled };
            }
        }
        for (s, &d) in db.iter_mut().zip(dr.iter()) {
            *s = *s + d;
        }
    }
}

with_avx2!(
    /// `dz` holds dy on entry and dz on return; `db` (zeroed) gets Σ_rows dz.
    fn bias_act_grad<T: Float>(y: &[T], dz: &mut [T], db: &mut [T], alpha: Option<T>) => bias_act_grad_rows
);

/// y = act(x W + b) for x [rows, k], W [k, n], b [n]; `alpha` None means
/// no activation.
struct Linear {
    alpha: Option<f64>,
}

/// Sizes of one product: rows of x, its width k, the output width n.
#[derive(Clone, Copy)]
struct Dims {
    rows: usize,
    k: usize,
    n: usize,
}

impl Linear {
    fn forward<T: Elem>(&self, x: &[T], w: &[T], b: &[T], d: Dims) -> Vec<T> {
        let mut out = vec![T::ZERO; d.rows * d.n];
        matmul_into(
            &mut out,
            (d.rows, d.n, d.k),
            x,
            (d.k, 1),
            w,
            (d.n, 1),
            false,
        );
        bias_act_in_place(&mut out, b, self.alpha.map(<T as Float>::from_f64));
        out
    }

    /// (x̄ if wanted, W̄, b̄) from x, W, y and ȳ.
    fn backward<T: Elem>(
        &self,
        (x, w, y, dy): (&[T], &[T], &[T], &[T]),
        d: Dims,
        want_dx: bool,
    ) -> (Option<Tensor>, Tensor, Tensor) {
        let mut dz = dy.to_vec();
        let mut db = vec![T::ZERO; d.n];
        bias_act_grad(y, &mut dz, &mut db, self.alpha.map(<T as Float>::from_f64));
        // W̄ = xᵀ z̄
        let mut dw = vec![T::ZERO; d.k * d.n];
        matmul_into(
            &mut dw,
            (d.k, d.n, d.rows),
            x,
            (1, d.k),
            &dz,
            (d.n, 1),
            false,
        );
        // x̄ = z̄ Wᵀ
        let dx = want_dx.then(|| {
            let mut dx = vec![T::ZERO; d.rows * d.k];
            matmul_into(
                &mut dx,
                (d.rows, d.k, d.n),
                &dz,
                (d.n, 1),
                w,
                (1, d.n),
                false,
            );
            T::tensor(dx, (d.rows, d.k))
        });
        (dx, T::tensor(dw, (d.k, d.n)), T::tensor(db, d.n))
    }
}

impl CustomOp3 for Linear {
    fn name(&self) -> &'static str {
        "pdw-linear"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (rows, k) = l1.shape().dims2()?;
        let (k2, n) = l2.shape().dims2()?;
        if k2 != k || l3.shape().dims1()? != n {
            candle_core::bail!(
                "linear: x {:?}, W {:?}, b {:?} do not fit",
                l1.shape(),
                l2.shape(),
                l3.shape()
            );
        }
        let d = Dims { rows, k, n };
        let out = match (s1, s2, s3) {
            (CpuStorage::F32(_), CpuStorage::F32(_), CpuStorage::F32(_)) => {
                f32::storage(self.forward::<f32>(
                    slice(s1, l1, "linear: x")?,
                    slice(s2, l2, "linear: W")?,
                    slice(s3, l3, "linear: b")?,
                    d,
                ))
            }
            (CpuStorage::F64(_), CpuStorage::F64(_), CpuStorage::F64(_)) => {
                f64::storage(self.forward::<f64>(
                    slice(s1, l1, "linear: x")?,
                    slice(s2, l2, "linear: W")?,
                    slice(s3, l3, "linear: b")?,
                    d,
                ))
            }
            _ => candle_core::bail!("linear: matching f32 or f64 inputs only"),
        };
        Ok((out, Shape::from((rows, n))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _b: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (rows, k) = x.dims2()?;
        let n = w.dim(1)?;
        let d = Dims { rows, k, n };
        // The observation fed to the first layer is not tracked: no x̄.
        let want_dx = x.track_op();
        let grad = grad.contiguous()?;
        // Read all four in place; copying them out was a tenth of the op.
        let (xs, xl) = x.storage_and_layout();
        let (ws, wl) = w.storage_and_layout();
        let (ys, yl) = res.storage_and_layout();
        let (gs, gl) = grad.storage_and_layout();
        let (xs, ws, ys, gs) = (
            cpu_storage(&xs, "linear")?,
            cpu_storage(&ws, "linear")?,
            cpu_storage(&ys, "linear")?,
            cpu_storage(&gs, "linear")?,
        );
        let (dx, dw, db) = match res.dtype() {
            DType::F32 => self.backward::<f32>(
                (
                    slice(xs, xl, "linear: x")?,
                    slice(ws, wl, "linear: W")?,
                    slice(ys, yl, "linear: y")?,
                    slice(gs, gl, "linear: ȳ")?,
                ),
                d,
                want_dx,
            ),
            DType::F64 => self.backward::<f64>(
                (
                    slice(xs, xl, "linear: x")?,
                    slice(ws, wl, "linear: W")?,
                    slice(ys, yl, "linear: y")?,
                    slice(gs, gl, "linear: ȳ")?,
                ),
                d,
                want_dx,
            ),
            other => candle_core::bail!("linear: {other:?} is not supported"),
        };
        Ok((dx, Some(dw), Some(db)))
    }
}

/// act(x W + b) with x [rows, k], W [k, n], b [n]: ELU(α) if `alpha` is
/// given, else none; forward and backward each one pass around the products.
pub fn linear(x: &Tensor, w: &Tensor, b: &Tensor, alpha: Option<f64>) -> Result<Tensor> {
    Ok(x.contiguous()?
        .apply_op3(&w.contiguous()?, &b.contiguous()?, Linear { alpha })?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    fn close(p: &Tensor, q: &Tensor) -> bool {
        let (p, q) = (
            p.flatten_all().unwrap().to_vec1::<f64>().unwrap(),
            q.flatten_all().unwrap().to_vec1::<f64>().unwrap(),
        );
        p.len() == q.len() && p.iter().zip(&q).all(|(a, b)| (a - b).abs() < 1e-12)
    }

    #[test]
    fn linear_matches_candle_ops_and_gradients() {
        let dev = Device::Cpu;
        let x = Var::from_vec(vec![-2.0f64, -0.5, 0.1, 0.3, 1.5, -1e-3], (3, 2), &dev).unwrap();
        let w = Var::from_vec(vec![0.7f64, -1.2, 0.4, 0.9, 0.3, -0.8], (2, 3), &dev).unwrap();
        let b = Var::from_vec(vec![0.2f64, -0.4, 0.05], 3, &dev).unwrap();
        let probe = Tensor::from_vec((1..=9).map(f64::from).collect(), (3, 3), &dev).unwrap();
        for alpha in [None, Some(1.0)] {
            let ours = linear(x.as_tensor(), w.as_tensor(), b.as_tensor(), alpha).unwrap();
            let pre = x
                .as_tensor()
                .matmul(w.as_tensor())
                .unwrap()
                .broadcast_add(b.as_tensor())
                .unwrap();
            let theirs = match alpha {
                Some(a) => pre.elu(a).unwrap(),
                None => pre,
            };
            assert!(close(&ours, &theirs));
            let loss = |y: &Tensor| y.mul(&probe).unwrap().sum_all().unwrap();
            let g1 = loss(&ours).backward().unwrap();
            let g2 = loss(&theirs).backward().unwrap();
            for v in [&x, &w, &b] {
                let (a, b) = (
                    g1.get(v.as_tensor()).unwrap(),
                    g2.get(v.as_tensor()).unwrap(),
                );
                assert!(close(a, b), "{alpha:?}");
            }
        }
        // An untracked input (an observation) gets no gradient, the weights still do.
        let obs = x.as_tensor().detach();
        let y = linear(&obs, w.as_tensor(), b.as_tensor(), Some(1.0)).unwrap();
        let g = y
            .mul(&probe)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        assert!(g.get(&obs).is_none());
        assert!(g.get(w.as_tensor()).is_some() && g.get(b.as_tensor()).is_some());
    }
}
