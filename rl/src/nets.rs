//! Networks: MLP (ELU) and single-layer LSTM followed by an MLP head, and
//! the actor-critic built from them.
//!
//! Parameters are created from the trainer's own seeded RNG (PyTorch's
//! default `nn.Linear`/`nn.LSTM` initialisation: U(±1/√fan_in)), so that a
//! seed fixes the initial weights and a checkpoint can restore them.

use candle_core::{DType, Device, Tensor, Var};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{Result, RlError};

/// Which network a policy (and its critic) uses.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum Arch {
    /// Feed-forward: hidden sizes, ELU between layers.
    Mlp {
        /// Hidden layer sizes.
        hidden: Vec<usize>,
    },
    /// Single-layer LSTM, then an MLP head.
    Lstm {
        /// LSTM hidden size.
        hidden: usize,
        /// MLP head hidden sizes.
        head: Vec<usize>,
    },
}

impl Arch {
    /// The paper's recurrent network: LSTM(256) then MLP [256, 128].
    pub fn paper_lstm() -> Self {
        Arch::Lstm {
            hidden: 256,
            head: vec![256, 128],
        }
    }

    /// The paper's feed-forward check (appendix app:arch): MLP [512, 256, 128].
    pub fn paper_mlp() -> Self {
        Arch::Mlp {
            hidden: vec![512, 256, 128],
        }
    }

    /// Whether the network carries a hidden state.
    pub fn is_recurrent(&self) -> bool {
        matches!(self, Arch::Lstm { .. })
    }
}

/// A named trainable parameter.
#[derive(Clone, Debug)]
pub struct Param {
    /// Stable name, used in checkpoints.
    pub name: String,
    /// The variable.
    pub var: Var,
}

pub(crate) fn uniform(
    rng: &mut ChaCha8Rng,
    shape: &[usize],
    bound: f64,
    dtype: DType,
    dev: &Device,
) -> Result<Var> {
    let n: usize = shape.iter().product();
    let data: Vec<f64> = (0..n).map(|_| rng.random_range(-bound..bound)).collect();
    let t = Tensor::from_vec(data, shape, dev)?.to_dtype(dtype)?;
    Ok(Var::from_tensor(&t)?)
}

/// y = x W + b, with W stored as [in, out].
#[derive(Clone, Debug)]
struct Linear {
    w: Var,
    b: Var,
}

impl Linear {
    fn new(
        rng: &mut ChaCha8Rng,
        fan_in: usize,
        out: usize,
        dtype: DType,
        dev: &Device,
    ) -> Result<Self> {
        let bound = 1.0 / (fan_in as f64).sqrt();
        Ok(Linear {
            w: uniform(rng, &[fan_in, out], bound, dtype, dev)?,
            b: uniform(rng, &[out], bound, dtype, dev)?,
        })
    }
}

/// The recurrent state of an LSTM: (h, c), each [batch, hidden].
#[derive(Clone, Debug)]
pub struct LstmState {
    /// Hidden output.
    pub h: Tensor,
    /// Cell state.
    pub c: Tensor,
}

impl LstmState {
    /// Zero state for `batch` sequences.
    pub fn zeros(batch: usize, hidden: usize, dtype: DType, dev: &Device) -> Result<Self> {
        Ok(LstmState {
            h: Tensor::zeros((batch, hidden), dtype, dev)?,
            c: Tensor::zeros((batch, hidden), dtype, dev)?,
        })
    }

    /// Zeroes the rows whose `keep` is 0 (episodes that ended).
    pub fn masked(&self, keep: &Tensor) -> Result<Self> {
        let k = keep.unsqueeze(1)?;
        Ok(LstmState {
            h: self.h.broadcast_mul(&k)?,
            c: self.c.broadcast_mul(&k)?,
        })
    }

    /// Rows `idx` of the state.
    pub fn select(&self, idx: &Tensor) -> Result<Self> {
        Ok(LstmState {
            h: self.h.index_select(idx, 0)?,
            c: self.c.index_select(idx, 0)?,
        })
    }

    /// The same state cut from the autograd graph.
    pub fn detach(&self) -> Self {
        LstmState {
            h: self.h.detach(),
            c: self.c.detach(),
        }
    }
}

#[derive(Clone, Debug)]
struct Lstm {
    w_ih: Var,
    w_hh: Var,
    b: Var,
    hidden: usize,
}

impl Lstm {
    fn new(
        rng: &mut ChaCha8Rng,
        input: usize,
        hidden: usize,
        dtype: DType,
        dev: &Device,
    ) -> Result<Self> {
        let bound = 1.0 / (hidden as f64).sqrt();
        Ok(Lstm {
            w_ih: uniform(rng, &[input, 4 * hidden], bound, dtype, dev)?,
            w_hh: uniform(rng, &[hidden, 4 * hidden], bound, dtype, dev)?,
            // PyTorch has b_ih + b_hh; their sum is one bias.
            b: uniform(rng, &[4 * hidden], bound, dtype, dev)?,
            hidden,
        })
    }

    /// x W_ih + b: the input part of the gates, for every step of a
    /// sequence (rows stacked) in one matrix product.
    fn input_gates(&self, x: &Tensor) -> Result<Tensor> {
        crate::fused::linear(x, self.w_ih.as_tensor(), self.b.as_tensor(), None)
    }

    /// Steps [T, B, in] from `s`, zeroing the state before step t where
    /// `keep[t]` is 0: (h_t for every step as [T·B, H] time-major, the
    /// state after the last step).
    fn run(&self, x: &Tensor, s: &LstmState, keep: &Tensor) -> Result<(Tensor, LstmState)> {
        let (steps, b, d) = x.dims3()?;
        if steps == 0 {
            return Err(RlError::invalid("x", "a sequence needs at least one step"));
        }
        let xg =
            self.input_gates(&x.reshape((steps * b, d))?)?
                .reshape((steps, b, 4 * self.hidden))?;
        let (h, c) = crate::lstm_op::lstm_sequence(&xg, self.w_hh.as_tensor(), &s.h, &s.c, keep)?;
        let last = LstmState {
            h: h.get(steps - 1)?,
            c: c.get(steps - 1)?,
        };
        Ok((h.reshape((steps * b, self.hidden))?, last))
    }
}

/// One network: optional LSTM, then linear layers with ELU between them.
#[derive(Clone, Debug)]
pub struct Net {
    lstm: Option<Lstm>,
    layers: Vec<Linear>,
}

impl Net {
    /// A network `input → arch → output`.
    pub fn new(
        rng: &mut ChaCha8Rng,
        arch: &Arch,
        input: usize,
        output: usize,
        dtype: DType,
        dev: &Device,
    ) -> Result<Self> {
        if input == 0 || output == 0 {
            return Err(RlError::invalid(
                "network",
                "input and output sizes must be positive",
            ));
        }
        let (lstm, hidden, mut fan_in) = match arch {
            Arch::Mlp { hidden } => (None, hidden.clone(), input),
            Arch::Lstm { hidden, head } => {
                if *hidden == 0 {
                    return Err(RlError::invalid(
                        "arch.hidden",
                        "LSTM size must be positive",
                    ));
                }
                (
                    Some(Lstm::new(rng, input, *hidden, dtype, dev)?),
                    head.clone(),
                    *hidden,
                )
            }
        };
        let mut layers = Vec::new();
        for h in hidden {
            if h == 0 {
                return Err(RlError::invalid("arch", "hidden sizes must be positive"));
            }
            layers.push(Linear::new(rng, fan_in, h, dtype, dev)?);
            fan_in = h;
        }
        layers.push(Linear::new(rng, fan_in, output, dtype, dev)?);
        Ok(Net { lstm, layers })
    }

    /// Hidden size of the LSTM, if any.
    pub fn recurrent_size(&self) -> Option<usize> {
        self.lstm.as_ref().map(|l| l.hidden)
    }

    fn head(&self, mut x: Tensor) -> Result<Tensor> {
        let last = self.layers.len() - 1;
        for (i, l) in self.layers.iter().enumerate() {
            // x W + b and ELU (none after the last layer) in one op.
            let alpha = (i != last).then_some(1.0);
            x = crate::fused::linear(&x, l.w.as_tensor(), l.b.as_tensor(), alpha)?;
        }
        Ok(x)
    }

    /// Feed-forward pass of a batch [B, in] → [B, out]; for an LSTM, one
    /// step from `state` (which is then required) returning the new state.
    pub fn forward(
        &self,
        x: &Tensor,
        state: Option<&LstmState>,
    ) -> Result<(Tensor, Option<LstmState>)> {
        match (&self.lstm, state) {
            (None, _) => Ok((self.head(x.clone())?, None)),
            (Some(l), Some(s)) => {
                let (b, d) = x.dims2()?;
                let keep = Tensor::ones((1, b), x.dtype(), x.device())?;
                let (h, s) = l.run(&x.reshape((1, b, d))?, s, &keep)?;
                Ok((self.head(h)?, Some(s)))
            }
            (Some(_), None) => Err(RlError::invalid(
                "state",
                "a recurrent network needs its hidden state",
            )),
        }
    }

    /// A whole sequence [T, B, in] → [T·B, out] (time-major rows), starting
    /// from `state` and zeroing it before step t wherever `keep[t]` is 0.
    pub fn forward_sequence(&self, x: &Tensor, state: &LstmState, keep: &Tensor) -> Result<Tensor> {
        let Some(l) = &self.lstm else {
            let (t, b, d) = x.dims3()?;
            return self.head(x.reshape((t * b, d))?);
        };
        self.head(l.run(x, state, keep)?.0)
    }

    /// The trainable parameters, in a fixed order, named under `prefix`.
    pub fn params(&self, prefix: &str) -> Vec<Param> {
        let mut out = Vec::new();
        let p = |name: String, var: &Var| Param {
            name,
            var: var.clone(),
        };
        if let Some(l) = &self.lstm {
            out.push(p(format!("{prefix}.lstm.w_ih"), &l.w_ih));
            out.push(p(format!("{prefix}.lstm.w_hh"), &l.w_hh));
            out.push(p(format!("{prefix}.lstm.b"), &l.b));
        }
        for (i, l) in self.layers.iter().enumerate() {
            out.push(p(format!("{prefix}.{i}.w"), &l.w));
            out.push(p(format!("{prefix}.{i}.b"), &l.b));
        }
        out
    }
}
