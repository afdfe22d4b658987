//! A whole LSTM sequence as one candle custom op: the forward pass over all
//! steps and back-propagation through time, each hand-written.
//!
//! Built from candle's element-wise ops, one LSTM step was about thirty
//! operations (slices, three sigmoids, two tanh, products, sums, masks), each
//! allocating its output and, backwards, several more temporaries: the
//! recurrent network's update spent more time there than in its matrix
//! products. Here a step is one matrix product `h W_hh` (gemm, as candle
//! itself uses) and one pass over the gates; backwards, one pass and one
//! product `dG W_hhᵀ` per step, and `dW_hh` as a single product over all
//! steps at the end, the way PyTorch's and cuDNN's LSTM kernels do it.
//!
//! Gates are ordered i, f, g, o as in PyTorch. The op saves what its
//! backward pass needs (the activated gates and the masked previous states)
//! inside itself, like PyTorch's `ctx.save_for_backward`, so that its output
//! is only the tensor callers use.

use std::sync::Mutex;

use candle_core::{CpuStorage, CustomOp3, Layout, Shape, Tensor};

use crate::cpu::{Elem, cpu_storage, matmul_into, slice};
use crate::error::Result;
use crate::float::{Float, with_avx2};

/// What the forward pass keeps for the backward pass, each time-major.
struct Saved<T> {
    /// Activated gates i, f, g, o: [T, B, 4H].
    gates: Vec<T>,
    /// Masked previous hidden state h_{t-1}·keep_t: [T, B, H].
    h_prev: Vec<T>,
    /// Masked previous cell state c_{t-1}·keep_t: [T, B, H].
    c_prev: Vec<T>,
    /// tanh(c_t): [T, B, H].
    tanh_c: Vec<T>,
    /// keep_t per row: [T, B].
    keep: Vec<T>,
}

enum SavedAny {
    F32(Saved<f32>),
    F64(Saved<f64>),
}

/// Output [2, T, B, H]: the hidden states h_t, then the cell states c_t.
///
/// Inputs: the input part of the gates `x W_ih + b` [T, B, 4H]; `W_hh`
/// [H, 4H]; and, packed into one vector, the initial h₀ [B, H], c₀ [B, H]
/// and the masks keep [T, B] (the state is multiplied by keep_t before step
/// t, which zeroes it where an episode ended). The initial state and masks
/// are constants of the op: no gradient flows into them, as in rsl_rl, whose
/// minibatches start from the hidden state saved during the rollout.
struct LstmSequence {
    steps: usize,
    batch: usize,
    hidden: usize,
    saved: Mutex<Option<SavedAny>>,
}

/// One step's gates to states, row by row: `gates` [B, 4H] holds the
/// pre-activations on entry and the activations i, f, g, o on return;
/// c_t = f·c_prev + i·g, h_t = o·tanh(c_t).
#[inline(always)]
fn cell_forward_rows<T: Float>(
    gates: &mut [T],
    c_prev: &[T],
    c_t: &mut [T],
    tanh_c: &mut [T],
    h_t: &mut [T],
    h: usize,
) {
    let rows = gates
        .chunks_exact_mut(4 * h)
        .zip(c_prev.chunks_exact(h))
        .zip(c_t.chunks_exact_mut(h))
        .zip(tanh_c.chunks_exact_mut(h))
        .zip(h_t.chunks_exact_mut(h));
    for ((((g4, cp), c), tc), ht) in rows {
        let (i, rest) = g4.split_at_mut(h);
        let (f, rest) = rest.split_at_mut(h);
        let (g, o) = rest.split_at_mut(h);
        for j in 0..h {
            let (iv, fv) = (i[j].sigmoid(), f[j].sigmoid());
            let (gv, ov) = (g[j].tanh(), o[j].sigmoid());
            (i[j], f[j], g[j], o[j]) = (iv, fv, gv, ov);
            let cv = fv * cp[j] + iv * gv;
            let th = cv.tanh();
            c[j] = cv;
            tc[j] = th;
            ht[j] = ov * th;
        }
    }
}

with_avx2!(
    fn cell_forward<T: Float>(
        gates: &mut [T],
        c_prev: &[T],
        c_t: &mut [T],
        tanh_c: &mut [T],
        h_t: &mut [T],
        h: usize,
    ) => cell_forward_rows
);

/// What one step's backward pass reads, each [B, ·] for that step.
struct StepSaved<'a, T> {
    gates: &'a [T],
    c_prev: &'a [T],
    tanh_c: &'a [T],
    keep: &'a [T],
}

/// The gradients one step's backward pass reads and writes.
struct StepGrads<'a, T> {
    /// dL/dh_t and dL/dc_t from the op's output.
    dh_out: &'a [T],
    dc_out: &'a [T],
    /// dL/dh_t from step t + 1 (read).
    dh_next: &'a [T],
    /// dL/dc_t from step t + 1 on entry, dL/dc_{t-1} on return.
    dc_next: &'a mut [T],
    /// dL/d(pre-activation gates) of step t (written).
    dgates: &'a mut [T],
}

#[inline(always)]
fn cell_backward_rows<T: Float>(g: StepGrads<'_, T>, s: StepSaved<'_, T>, h: usize) {
    let rows = g
        .dgates
        .chunks_exact_mut(4 * h)
        .zip(s.gates.chunks_exact(4 * h))
        .zip(g.dc_next.chunks_exact_mut(h))
        .enumerate();
    for (r, ((dg4, a4), dcn)) in rows {
        let x = r * h;
        let (i, rest) = a4.split_at(h);
        let (f, rest) = rest.split_at(h);
        let (gg, o) = rest.split_at(h);
        let (di, rest) = dg4.split_at_mut(h);
        let (df, rest) = rest.split_at_mut(h);
        let (dgg, dout) = rest.split_at_mut(h);
        let (dh_out, dc_out) = (&g.dh_out[x..x + h], &g.dc_out[x..x + h]);
        let (dh_next, cp, tc) = (
            &g.dh_next[x..x + h],
            &s.c_prev[x..x + h],
            &s.tanh_c[x..x + h],
        );
        let keep = s.keep[r];
        for j in 0..h {
            let dh = dh_out[j] + dh_next[j];
            let th = tc[j];
            let dc = dc_out[j] + dcn[j] + dh * o[j] * (T::ONE - th * th);
            di[j] = dc * gg[j] * i[j] * (T::ONE - i[j]);
            df[j] = dc * cp[j] * f[j] * (T::ONE - f[j]);
            dgg[j] = dc * i[j] * (T::ONE - gg[j] * gg[j]);
            dout[j] = dh * th * o[j] * (T::ONE - o[j]);
            // c_{t-1} entered step t as c_{t-1}·keep_t.
            dcn[j] = dc * f[j] * keep;
        }
    }
}

with_avx2!(
    fn cell_backward<T: Float>(g: StepGrads<'_, T>, s: StepSaved<'_, T>, h: usize) => cell_backward_rows
);

impl LstmSequence {
    fn forward<T: Elem>(&self, xg: &[T], w_hh: &[T], init: &[T]) -> (Vec<T>, Saved<T>) {
        let (steps, b, h) = (self.steps, self.batch, self.hidden);
        let (g4, bh) = (4 * h, b * h);
        let (h0, rest) = init.split_at(bh);
        let (c0, keep) = rest.split_at(bh);
        let mut out = vec![T::ZERO; 2 * steps * bh];
        let mut saved = Saved {
            gates: xg.to_vec(),
            h_prev: vec![T::ZERO; steps * bh],
            c_prev: vec![T::ZERO; steps * bh],
            tanh_c: vec![T::ZERO; steps * bh],
            keep: keep.to_vec(),
        };
        let (hs, cs) = out.split_at_mut(steps * bh);
        for t in 0..steps {
            let (h_last, c_last) = if t == 0 {
                (h0, c0)
            } else {
                (&hs[(t - 1) * bh..t * bh], &cs[(t - 1) * bh..t * bh])
            };
            let hp = &mut saved.h_prev[t * bh..(t + 1) * bh];
            let cp = &mut saved.c_prev[t * bh..(t + 1) * bh];
            for r in 0..b {
                let k = keep[t * b + r];
                for j in r * h..(r + 1) * h {
                    hp[j] = h_last[j] * k;
                    cp[j] = c_last[j] * k;
                }
            }
            let gates = &mut saved.gates[t * b * g4..(t + 1) * b * g4];
            // gates = x W_ih + b + h_{t-1} W_hh
            matmul_into(gates, (b, g4, h), hp, (h, 1), w_hh, (g4, 1), true);
            let tc = &mut saved.tanh_c[t * bh..(t + 1) * bh];
            let (h_t, c_t) = (&mut hs[t * bh..(t + 1) * bh], &mut cs[t * bh..(t + 1) * bh]);
            cell_forward(gates, cp, c_t, tc, h_t, h);
        }
        (out, saved)
    }

    /// (dxg [T, B, 4H], dW_hh [H, 4H]) from the gradient of the output.
    fn backward<T: Elem>(&self, s: &Saved<T>, w_hh: &[T], grad: &[T]) -> (Vec<T>, Vec<T>) {
        let (steps, b, h) = (self.steps, self.batch, self.hidden);
        let (g4, bh) = (4 * h, b * h);
        let (dh_out, dc_out) = grad.split_at(steps * bh);
        let mut dgates = vec![T::ZERO; steps * b * g4];
        // Gradients reaching h_t and c_t from step t + 1.
        let mut dh_next = vec![T::ZERO; bh];
        let mut dc_next = vec![T::ZERO; bh];
        for t in (0..steps).rev() {
            let dg_t = &mut dgates[t * b * g4..(t + 1) * b * g4];
            cell_backward(
                StepGrads {
                    dh_out: &dh_out[t * bh..(t + 1) * bh],
                    dc_out: &dc_out[t * bh..(t + 1) * bh],
                    dh_next: &dh_next,
                    dc_next: &mut dc_next,
                    dgates: dg_t,
                },
                StepSaved {
                    gates: &s.gates[t * b * g4..(t + 1) * b * g4],
                    c_prev: &s.c_prev[t * bh..(t + 1) * bh],
                    tanh_c: &s.tanh_c[t * bh..(t + 1) * bh],
                    keep: &s.keep[t * b..(t + 1) * b],
                },
                h,
            );
            if t > 0 {
                // dh_{t-1} = (dG_t W_hhᵀ)·keep_t
                let dg_t = &dgates[t * b * g4..(t + 1) * b * g4];
                matmul_into(
                    &mut dh_next,
                    (b, h, g4),
                    dg_t,
                    (g4, 1),
                    w_hh,
                    (1, g4),
                    false,
                );
                for r in 0..b {
                    let k = s.keep[t * b + r];
                    for x in &mut dh_next[r * h..(r + 1) * h] {
                        *x *= k;
                    }
                }
            }
        }
        // dW_hh = Σ_t h_prevᵀ dG_t, one product over all T·B rows.
        let mut dw = vec![T::ZERO; h * g4];
        matmul_into(
            &mut dw,
            (h, g4, steps * b),
            &s.h_prev,
            (1, h),
            &dgates,
            (g4, 1),
            false,
        );
        (dgates, dw)
    }
}

impl CustomOp3 for LstmSequence {
    fn name(&self) -> &'static str {
        "pdw-lstm-sequence"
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
        let (steps, b, h) = (self.steps, self.batch, self.hidden);
        if l1.shape().dims() != [steps, b, 4 * h]
            || l2.shape().dims() != [h, 4 * h]
            || l3.shape().elem_count() != 2 * b * h + steps * b
        {
            candle_core::bail!(
                "lstm sequence: shapes {:?}, {:?}, {:?} for T={steps}, B={b}, H={h}",
                l1.shape(),
                l2.shape(),
                l3.shape()
            );
        }
        let mut saved = self
            .saved
            .lock()
            .map_err(|_| candle_core::Error::Msg("lstm sequence: poisoned".into()))?;
        let out = match (s1, s2, s3) {
            (CpuStorage::F32(_), CpuStorage::F32(_), CpuStorage::F32(_)) => {
                let (out, s) = self.forward::<f32>(
                    slice(s1, l1, "lstm sequence: gates")?,
                    slice(s2, l2, "lstm sequence: W_hh")?,
                    slice(s3, l3, "lstm sequence: state")?,
                );
                *saved = Some(SavedAny::F32(s));
                f32::storage(out)
            }
            (CpuStorage::F64(_), CpuStorage::F64(_), CpuStorage::F64(_)) => {
                let (out, s) = self.forward::<f64>(
                    slice(s1, l1, "lstm sequence: gates")?,
                    slice(s2, l2, "lstm sequence: W_hh")?,
                    slice(s3, l3, "lstm sequence: state")?,
                );
                *saved = Some(SavedAny::F64(s));
                f64::storage(out)
            }
            _ => candle_core::bail!("lstm sequence: matching f32 or f64 inputs only"),
        };
        Ok((out, Shape::from((2, steps, b, h))))
    }

    fn bwd(
        &self,
        _xg: &Tensor,
        w_hh: &Tensor,
        _init: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (steps, b, h) = (self.steps, self.batch, self.hidden);
        let saved = self
            .saved
            .lock()
            .map_err(|_| candle_core::Error::Msg("lstm sequence: poisoned".into()))?;
        let Some(saved) = saved.as_ref() else {
            candle_core::bail!("lstm sequence: backward before forward");
        };
        let grad = grad.contiguous()?;
        let w = w_hh.contiguous()?;
        let (gs, gl) = grad.storage_and_layout();
        let (ws, wl) = w.storage_and_layout();
        let (gs, ws) = (
            cpu_storage(&gs, "lstm sequence")?,
            cpu_storage(&ws, "lstm sequence")?,
        );
        let (xg_shape, w_shape) = ((steps, b, 4 * h), (h, 4 * h));
        let (dxg, dw) = match saved {
            SavedAny::F32(s) => {
                let (dxg, dw) = self.backward::<f32>(
                    s,
                    slice(ws, wl, "lstm sequence: W_hh")?,
                    slice(gs, gl, "lstm sequence: gradient")?,
                );
                (f32::tensor(dxg, xg_shape), f32::tensor(dw, w_shape))
            }
            SavedAny::F64(s) => {
                let (dxg, dw) = self.backward::<f64>(
                    s,
                    slice(ws, wl, "lstm sequence: W_hh")?,
                    slice(gs, gl, "lstm sequence: gradient")?,
                );
                (f64::tensor(dxg, xg_shape), f64::tensor(dw, w_shape))
            }
        };
        Ok((Some(dxg), Some(dw), None))
    }
}

/// Runs the LSTM over `xg` = x W_ih + b [T, B, 4H] from (h₀, c₀) [B, H],
/// zeroing the state before step t where `keep` [T, B] is 0; returns
/// (h_t, c_t) for every step, each [T, B, H].
pub fn lstm_sequence(
    xg: &Tensor,
    w_hh: &Tensor,
    h0: &Tensor,
    c0: &Tensor,
    keep: &Tensor,
) -> Result<(Tensor, Tensor)> {
    let (steps, batch, g4) = xg.dims3()?;
    let hidden = g4 / 4;
    let init = Tensor::cat(
        &[
            h0.detach().flatten_all()?,
            c0.detach().flatten_all()?,
            keep.detach().flatten_all()?.to_dtype(xg.dtype())?,
        ],
        0,
    )?;
    let out = xg.contiguous()?.apply_op3(
        &w_hh.contiguous()?,
        &init,
        LstmSequence {
            steps,
            batch,
            hidden,
            saved: Mutex::new(None),
        },
    )?;
    Ok((out.get(0)?, out.get(1)?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device, Var};
    use rand::{Rng, SeedableRng};

    /// The same LSTM from candle's own ops, step by step.
    fn reference(
        xg: &Tensor,
        w_hh: &Tensor,
        h0: &Tensor,
        c0: &Tensor,
        keep: &Tensor,
    ) -> (Tensor, Tensor) {
        let (steps, _, g4) = xg.dims3().unwrap();
        let hs = g4 / 4;
        let (mut h, mut c) = (h0.clone(), c0.clone());
        let (mut hv, mut cv) = (Vec::new(), Vec::new());
        for t in 0..steps {
            let k = keep.get(t).unwrap().unsqueeze(1).unwrap();
            let hp = h.broadcast_mul(&k).unwrap();
            let cp = c.broadcast_mul(&k).unwrap();
            let gates = xg.get(t).unwrap().add(&hp.matmul(w_hh).unwrap()).unwrap();
            let part = |n: usize| gates.narrow(1, n * hs, hs).unwrap();
            let sigmoid = |x: Tensor| {
                x.neg()
                    .unwrap()
                    .exp()
                    .unwrap()
                    .affine(1.0, 1.0)
                    .unwrap()
                    .recip()
                    .unwrap()
            };
            let i = sigmoid(part(0));
            let f = sigmoid(part(1));
            let g = part(2).tanh().unwrap();
            let o = sigmoid(part(3));
            c = f.mul(&cp).unwrap().add(&i.mul(&g).unwrap()).unwrap();
            h = o.mul(&c.tanh().unwrap()).unwrap();
            hv.push(h.unsqueeze(0).unwrap());
            cv.push(c.unsqueeze(0).unwrap());
        }
        (Tensor::cat(&hv, 0).unwrap(), Tensor::cat(&cv, 0).unwrap())
    }

    fn max_diff(a: &Tensor, b: &Tensor) -> f64 {
        a.sub(b)
            .unwrap()
            .abs()
            .unwrap()
            .flatten_all()
            .unwrap()
            .max(0)
            .unwrap()
            .to_scalar::<f64>()
            .unwrap()
    }

    #[test]
    fn sequence_op_matches_candle_ops_forward_and_backward() {
        let dev = Device::Cpu;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let (steps, b, h) = (5, 3, 4);
        let mut rand =
            |n: usize| -> Vec<f64> { (0..n).map(|_| rng.random_range(-1.0..1.0)).collect() };
        let xg = Var::from_vec(rand(steps * b * 4 * h), (steps, b, 4 * h), &dev).unwrap();
        let w = Var::from_vec(rand(h * 4 * h), (h, 4 * h), &dev).unwrap();
        let h0 = Tensor::from_vec(rand(b * h), (b, h), &dev).unwrap();
        let c0 = Tensor::from_vec(rand(b * h), (b, h), &dev).unwrap();
        // An episode ends in row 1 before step 2 and in row 2 before step 4.
        let mut keep = vec![1.0f64; steps * b];
        keep[2 * b + 1] = 0.0;
        keep[4 * b + 2] = 0.0;
        let keep = Tensor::from_vec(keep, (steps, b), &dev).unwrap();
        let wh = Tensor::from_vec(rand(steps * b * h), (steps, b, h), &dev).unwrap();
        let wc = Tensor::from_vec(rand(steps * b * h), (steps, b, h), &dev).unwrap();

        let (h1, c1) = lstm_sequence(xg.as_tensor(), w.as_tensor(), &h0, &c0, &keep).unwrap();
        let (h2, c2) = reference(xg.as_tensor(), w.as_tensor(), &h0, &c0, &keep);
        assert!(max_diff(&h1, &h2) < 1e-12);
        assert!(max_diff(&c1, &c2) < 1e-12);

        // A loss through both outputs, so that dh and dc paths are checked.
        let loss = |h: &Tensor, c: &Tensor| {
            h.mul(&wh)
                .unwrap()
                .sum_all()
                .unwrap()
                .add(&c.mul(&wc).unwrap().sum_all().unwrap())
                .unwrap()
        };
        let g1 = loss(&h1, &c1).backward().unwrap();
        let g2 = loss(&h2, &c2).backward().unwrap();
        for v in [&xg, &w] {
            let d = max_diff(
                g1.get(v.as_tensor()).unwrap(),
                g2.get(v.as_tensor()).unwrap(),
            );
            assert!(d < 1e-12, "gradient differs by {d}");
        }
        // And in f32, the type the trainer runs in.
        let f = |t: &Tensor| t.to_dtype(DType::F32).unwrap();
        let (h3, _) = lstm_sequence(
            &f(xg.as_tensor()),
            &f(w.as_tensor()),
            &f(&h0),
            &f(&c0),
            &f(&keep),
        )
        .unwrap();
        assert!(max_diff(&h3.to_dtype(DType::F64).unwrap(), &h2) < 1e-5);
    }
}
