//! Adam (β = 0.9, 0.999, ε = 1e-8, as torch.optim.Adam), with its moments
//! exposed so that a checkpoint holds the whole optimiser state.

use candle_core::backprop::GradStore;
use candle_core::{DType, Tensor};

use crate::cpu::{Elem, cpu_storage, slice};
use crate::error::Result;
use crate::float::Float;
use crate::nets::Param;

/// Adam over a fixed list of parameters.
#[derive(Debug)]
pub struct Adam {
    /// Learning rate (the KL rule changes it between minibatches).
    pub lr: f64,
    pub(crate) step: u64,
    pub(crate) m: Vec<Tensor>,
    pub(crate) v: Vec<Tensor>,
}

const BETA1: f64 = 0.9;
const BETA2: f64 = 0.999;
const EPS: f64 = 1e-8;

impl Adam {
    /// Zero moments for `params`.
    pub fn new(params: &[Param], lr: f64) -> Result<Self> {
        let zeros = |p: &Param| p.var.as_tensor().zeros_like();
        Ok(Adam {
            lr,
            step: 0,
            m: params
                .iter()
                .map(zeros)
                .collect::<candle_core::Result<_>>()?,
            v: params
                .iter()
                .map(zeros)
                .collect::<candle_core::Result<_>>()?,
        })
    }

    /// Global L2 norm of the gradients of `params`.
    pub fn grad_norm(params: &[Param], grads: &GradStore) -> Result<f64> {
        let mut sq = 0.0f64;
        for p in params {
            if let Some(g) = grads.get(p.var.as_tensor()) {
                let g = g.contiguous()?;
                let (s, l) = g.storage_and_layout();
                let s = cpu_storage(&s, "adam")?;
                sq += match g.dtype() {
                    DType::F32 => sum_sq(slice::<f32>(s, l, "adam: gradient")?),
                    DType::F64 => sum_sq(slice::<f64>(s, l, "adam: gradient")?),
                    other => return Err(unsupported(other)),
                };
            }
        }
        Ok(sq.sqrt())
    }

    /// One step with every gradient multiplied by `scale` (gradient clipping).
    pub fn step(&mut self, params: &[Param], grads: &GradStore, scale: f64) -> Result<()> {
        self.step += 1;
        let t = self.step as i32;
        let k = StepConsts {
            lr: self.lr,
            scale,
            bc1: 1.0 - BETA1.powi(t),
            bc2: 1.0 - BETA2.powi(t),
        };
        for (i, p) in params.iter().enumerate() {
            let Some(g) = grads.get(p.var.as_tensor()) else {
                continue;
            };
            let w = p.var.as_tensor();
            // New plain tensors, outside any graph: the next step must not
            // chain onto this one's.
            let (m, v, w) = match w.dtype() {
                DType::F32 => k.apply::<f32>(g, &self.m[i], &self.v[i], w)?,
                DType::F64 => k.apply::<f64>(g, &self.m[i], &self.v[i], w)?,
                other => return Err(unsupported(other)),
            };
            p.var.set(&w)?;
            self.m[i] = m;
            self.v[i] = v;
        }
        Ok(())
    }
}

fn unsupported(d: DType) -> crate::error::RlError {
    crate::error::RlError::invalid("dtype", format!("{d:?} is not supported"))
}

fn sum_sq<T: Float>(v: &[T]) -> f64 {
    v.iter().map(|x| x.to_f64() * x.to_f64()).sum()
}

/// The constants of one Adam step.
struct StepConsts {
    lr: f64,
    scale: f64,
    bc1: f64,
    bc2: f64,
}

impl StepConsts {
    /// The update of [`StepConsts::apply`] over equally long slices
    /// (gradient, m, v, w) into (m', v', w'), element by element in f64.
    /// Written as one loop over indices with no pushes so that the compiler
    /// runs it two (SSE2) or more elements at a time: the same IEEE
    /// operations in the same order on every element, so bit for bit what
    /// a scalar loop gives (`vectorised_steps_are_the_scalar_ones_bit_for_bit`).
    #[inline(always)]
    fn apply_slices<T: Float>(
        &self,
        from: (&[T], &[T], &[T], &[T]),
        to: (&mut [T], &mut [T], &mut [T]),
    ) {
        let (g, m, v, w) = from;
        let (mo, vo, wo) = to;
        let n = w.len();
        let (g, m, v) = (&g[..n], &m[..n], &v[..n]);
        let (mo, vo, wo) = (&mut mo[..n], &mut vo[..n], &mut wo[..n]);
        for j in 0..n {
            let gj = g[j].to_f64() * self.scale;
            let mj = BETA1 * m[j].to_f64() + (1.0 - BETA1) * gj;
            let vj = BETA2 * v[j].to_f64() + (1.0 - BETA2) * gj * gj;
            let update = self.lr * (mj / self.bc1) / ((vj / self.bc2).sqrt() + EPS);
            mo[j] = T::from_f64(mj);
            vo[j] = T::from_f64(vj);
            wo[j] = T::from_f64(w[j].to_f64() - update);
        }
    }

    /// (m', v', w') from the gradient, the moments and the weights, in one
    /// pass (in f64) instead of a dozen candle ops each allocating a copy.
    fn apply<T: Elem>(
        &self,
        g: &Tensor,
        m: &Tensor,
        v: &Tensor,
        w: &Tensor,
    ) -> Result<(Tensor, Tensor, Tensor)> {
        let shape = w.shape().clone();
        let (g, m, v, w) = (
            g.contiguous()?,
            m.contiguous()?,
            v.contiguous()?,
            w.contiguous()?,
        );
        let (gs, gl) = g.storage_and_layout();
        let (ms, ml) = m.storage_and_layout();
        let (vs, vl) = v.storage_and_layout();
        let (ws, wl) = w.storage_and_layout();
        let g = slice::<T>(cpu_storage(&gs, "adam")?, gl, "adam: gradient")?;
        let m = slice::<T>(cpu_storage(&ms, "adam")?, ml, "adam: m")?;
        let v = slice::<T>(cpu_storage(&vs, "adam")?, vl, "adam: v")?;
        let w = slice::<T>(cpu_storage(&ws, "adam")?, wl, "adam: weights")?;
        let n = w.len();
        let (mut m2, mut v2, mut w2) = (vec![T::ZERO; n], vec![T::ZERO; n], vec![T::ZERO; n]);
        self.apply_slices((g, m, v, w), (&mut m2, &mut v2, &mut w2));
        Ok((
            T::tensor(m2, shape.clone()),
            T::tensor(v2, shape.clone()),
            T::tensor(w2, shape),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    /// The loop of `apply_slices` (vectorised by the compiler) gives the
    /// bits of the element-by-element scalar update it replaced, for f32
    /// and f64, on values of mixed sign and magnitude.
    #[test]
    fn vectorised_steps_are_the_scalar_ones_bit_for_bit() {
        fn scalar<T: Float>(k: &StepConsts, g: T, m: T, v: T, w: T) -> (T, T, T) {
            let gj = g.to_f64() * k.scale;
            let mj = BETA1 * m.to_f64() + (1.0 - BETA1) * gj;
            let vj = BETA2 * v.to_f64() + (1.0 - BETA2) * gj * gj;
            let update = k.lr * (mj / k.bc1) / ((vj / k.bc2).sqrt() + EPS);
            (
                T::from_f64(mj),
                T::from_f64(vj),
                T::from_f64(w.to_f64() - update),
            )
        }
        fn check<T: Float + std::fmt::Debug>(bits: impl Fn(T) -> u64) {
            let k = StepConsts {
                lr: 3e-4,
                scale: 0.7,
                bc1: 1.0 - BETA1.powi(7),
                bc2: 1.0 - BETA2.powi(7),
            };
            // A deterministic spread of values over twelve decades (n = 1027:
            // whole vectors and a remainder).
            let n = 1027;
            let val = |i: usize, s: f64| {
                let x = ((i as f64 * 0.618_033_988_75 + s).fract() - 0.5) * 2.0;
                T::from_f64(x * 10f64.powi((i % 13) as i32 - 8))
            };
            let g: Vec<T> = (0..n).map(|i| val(i, 0.1)).collect();
            let m: Vec<T> = (0..n).map(|i| val(i, 0.3)).collect();
            let v: Vec<T> = (0..n)
                .map(|i| T::from_f64(val(i, 0.7).to_f64().abs()))
                .collect();
            let w: Vec<T> = (0..n).map(|i| val(i, 0.9)).collect();
            let (mut mo, mut vo, mut wo) = (vec![T::ZERO; n], vec![T::ZERO; n], vec![T::ZERO; n]);
            k.apply_slices((&g, &m, &v, &w), (&mut mo, &mut vo, &mut wo));
            for j in 0..n {
                let (ms, vs, ws) = scalar(&k, g[j], m[j], v[j], w[j]);
                assert_eq!(
                    (bits(mo[j]), bits(vo[j]), bits(wo[j])),
                    (bits(ms), bits(vs), bits(ws)),
                    "element {j}"
                );
            }
        }
        check::<f32>(|x| x.to_bits() as u64);
        check::<f64>(|x| x.to_bits());
    }

    /// Two steps of torch.optim.Adam's update on two weights, written out.
    #[test]
    fn steps_follow_torch_adam() {
        let dev = Device::Cpu;
        let w = Var::from_vec(vec![1.0f64, -2.0], 2, &dev).unwrap();
        let params = vec![Param {
            name: "w".into(),
            var: w.clone(),
        }];
        let mut adam = Adam::new(&params, 0.1).unwrap();
        // Loss Σ c·w with c = (0.5, −3): gradient c, scaled by 0.5 (clipping).
        let c = Tensor::from_vec(vec![0.5f64, -3.0], 2, &dev).unwrap();
        let (mut m, mut v, mut want) = ([0.0f64; 2], [0.0f64; 2], [1.0f64, -2.0]);
        for t in 1..=2 {
            let grads = w
                .as_tensor()
                .mul(&c)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            assert!(
                (Adam::grad_norm(&params, &grads).unwrap() - (0.25f64 + 9.0).sqrt()).abs() < 1e-12
            );
            adam.step(&params, &grads, 0.5).unwrap();
            for j in 0..2 {
                let g = [0.5, -3.0][j] * 0.5;
                m[j] = 0.9 * m[j] + 0.1 * g;
                v[j] = 0.999 * v[j] + 0.001 * g * g;
                let mh = m[j] / (1.0 - 0.9f64.powi(t));
                let vh = v[j] / (1.0 - 0.999f64.powi(t));
                want[j] -= 0.1 * mh / (vh.sqrt() + 1e-8);
            }
            let got = w.as_tensor().to_vec1::<f64>().unwrap();
            for j in 0..2 {
                assert!(
                    (got[j] - want[j]).abs() < 1e-12,
                    "step {t}: {got:?} vs {want:?}"
                );
            }
        }
        // The first step moves each weight by lr against its gradient's sign.
        assert!((want[0] - (1.0 - 0.2)).abs() < 0.05);
    }
}
