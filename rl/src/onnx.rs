//! A trained actor as an ONNX model, for the robot side (ONNX Runtime on
//! the G1's computer, as Unitree's deploy code runs it).
//!
//! The graph is what [`Policy::act`] computes, in the same order: the
//! observation normaliser `(x − μ)/(σ + 0.01)` as two nodes, then `Gemm`
//! and `Elu` per layer; an LSTM policy (the paper's, Sec. IV-B) runs one
//! ONNX `LSTM` step whose state is an explicit input and output (`h_in`,
//! `c_in` → `h_out`, `c_out`, zeros at an episode's start), as Isaac Lab's
//! and Unitree's recurrent exports do. Opset 11, the opset mjlab writes.
//!
//! The protobuf messages are the subset of `onnx.proto` (ONNX 1.x, proto3)
//! that such a graph needs, encoded by `prost`; field numbers are the
//! ones of `onnx.proto`.

use crate::error::{Result, RlError};
use crate::policy::Policy;

/// The ONNX IR version that goes with opset 11 (ONNX 1.6).
const IR_VERSION: i64 = 6;
/// The operator set the graph uses.
pub const OPSET: i64 = 11;
/// `TensorProto.DataType.FLOAT`.
const FLOAT: i32 = 1;

/// `onnx.proto` messages (only the fields this exporter writes or reads).
#[allow(missing_docs)]
pub mod proto {
    #[derive(Clone, PartialEq, prost::Message)]
    pub struct ModelProto {
        #[prost(int64, tag = "1")]
        pub ir_version: i64,
        #[prost(string, tag = "2")]
        pub producer_name: String,
        #[prost(string, tag = "3")]
        pub producer_version: String,
        #[prost(string, tag = "6")]
        pub doc_string: String,
        #[prost(message, optional, tag = "7")]
        pub graph: Option<GraphProto>,
        #[prost(message, repeated, tag = "8")]
        pub opset_import: Vec<OperatorSetIdProto>,
        #[prost(message, repeated, tag = "14")]
        pub metadata_props: Vec<StringStringEntryProto>,
    }

    #[derive(Clone, PartialEq, prost::Message)]
    pub struct OperatorSetIdProto {
        #[prost(string, tag = "1")]
        pub domain: String,
        #[prost(int64, tag = "2")]
        pub version: i64,
    }

    #[derive(Clone, PartialEq, prost::Message)]
    pub struct StringStringEntryProto {
        #[prost(string, tag = "1")]
        pub key: String,
        #[prost(string, tag = "2")]
        pub value: String,
    }

    #[derive(Clone, PartialEq, prost::Message)]
    pub struct GraphProto {
        #[prost(message, repeated, tag = "1")]
        pub node: Vec<NodeProto>,
        #[prost(string, tag = "2")]
        pub name: String,
        #[prost(message, repeated, tag = "5")]
        pub initializer: Vec<TensorProto>,
        #[prost(string, tag = "10")]
        pub doc_string: String,
        #[prost(message, repeated, tag = "11")]
        pub input: Vec<ValueInfoProto>,
        #[prost(message, repeated, tag = "12")]
        pub output: Vec<ValueInfoProto>,
    }

    #[derive(Clone, PartialEq, prost::Message)]
    pub struct NodeProto {
        #[prost(string, repeated, tag = "1")]
        pub input: Vec<String>,
        #[prost(string, repeated, tag = "2")]
        pub output: Vec<String>,
        #[prost(string, tag = "3")]
        pub name: String,
        #[prost(string, tag = "4")]
        pub op_type: String,
        #[prost(message, repeated, tag = "5")]
        pub attribute: Vec<AttributeProto>,
    }

    #[derive(Clone, PartialEq, prost::Message)]
    pub struct AttributeProto {
        #[prost(string, tag = "1")]
        pub name: String,
        #[prost(float, tag = "2")]
        pub f: f32,
        #[prost(int64, tag = "3")]
        pub i: i64,
        #[prost(int64, repeated, tag = "8")]
        pub ints: Vec<i64>,
        /// `AttributeType`: FLOAT 1, INT 2, INTS 7.
        #[prost(int32, tag = "20")]
        pub r#type: i32,
    }

    #[derive(Clone, PartialEq, prost::Message)]
    pub struct TensorProto {
        #[prost(int64, repeated, tag = "1")]
        pub dims: Vec<i64>,
        #[prost(int32, tag = "2")]
        pub data_type: i32,
        #[prost(string, tag = "8")]
        pub name: String,
        /// Little-endian values, row-major.
        #[prost(bytes = "vec", tag = "9")]
        pub raw_data: Vec<u8>,
    }

    #[derive(Clone, PartialEq, prost::Message)]
    pub struct ValueInfoProto {
        #[prost(string, tag = "1")]
        pub name: String,
        #[prost(message, optional, tag = "2")]
        pub r#type: Option<TypeProto>,
        #[prost(string, tag = "3")]
        pub doc_string: String,
    }

    /// `TypeProto` with its `tensor_type` arm (a oneof on the wire is a
    /// field like any other).
    #[derive(Clone, PartialEq, prost::Message)]
    pub struct TypeProto {
        #[prost(message, optional, tag = "1")]
        pub tensor_type: Option<TensorTypeProto>,
    }

    #[derive(Clone, PartialEq, prost::Message)]
    pub struct TensorTypeProto {
        #[prost(int32, tag = "1")]
        pub elem_type: i32,
        #[prost(message, optional, tag = "2")]
        pub shape: Option<TensorShapeProto>,
    }

    #[derive(Clone, PartialEq, prost::Message)]
    pub struct TensorShapeProto {
        #[prost(message, repeated, tag = "1")]
        pub dim: Vec<Dimension>,
    }

    /// A dimension: a size, or a name for one chosen at run time.
    #[derive(Clone, PartialEq, prost::Message)]
    pub struct Dimension {
        #[prost(int64, optional, tag = "1")]
        pub dim_value: Option<i64>,
        #[prost(string, optional, tag = "2")]
        pub dim_param: Option<String>,
    }
}

use proto::*;

/// One dimension of a graph input or output.
enum Dim {
    Fixed(usize),
    /// The batch: environments (or robots) evaluated at once.
    Batch,
}

fn value_info(name: &str, dims: &[Dim], doc: &str) -> ValueInfoProto {
    let dim = dims
        .iter()
        .map(|d| match d {
            Dim::Fixed(n) => Dimension {
                dim_value: Some(*n as i64),
                dim_param: None,
            },
            Dim::Batch => Dimension {
                dim_value: None,
                dim_param: Some("batch".into()),
            },
        })
        .collect();
    ValueInfoProto {
        name: name.into(),
        r#type: Some(TypeProto {
            tensor_type: Some(TensorTypeProto {
                elem_type: FLOAT,
                shape: Some(TensorShapeProto { dim }),
            }),
        }),
        doc_string: doc.into(),
    }
}

fn tensor(name: &str, dims: &[usize], values: &[f32]) -> TensorProto {
    debug_assert_eq!(dims.iter().product::<usize>(), values.len());
    TensorProto {
        dims: dims.iter().map(|d| *d as i64).collect(),
        data_type: FLOAT,
        name: name.into(),
        raw_data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
    }
}

fn node(op: &str, name: &str, inputs: &[&str], outputs: &[&str]) -> NodeProto {
    NodeProto {
        input: inputs.iter().map(|s| s.to_string()).collect(),
        output: outputs.iter().map(|s| s.to_string()).collect(),
        name: name.into(),
        op_type: op.into(),
        attribute: Vec::new(),
    }
}

fn float_attr(name: &str, f: f32) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        f,
        r#type: 1,
        ..Default::default()
    }
}

fn int_attr(name: &str, i: i64) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        i,
        r#type: 2,
        ..Default::default()
    }
}

fn ints_attr(name: &str, ints: &[i64]) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        ints: ints.to_vec(),
        r#type: 7,
        ..Default::default()
    }
}

/// A parameter of the policy's actor as row-major f32 with its shape.
fn param(policy: &Policy, name: &str) -> Result<(Vec<f32>, Vec<usize>)> {
    let p = policy
        .actor()
        .params("actor")
        .into_iter()
        .find(|p| p.name == name)
        .ok_or_else(|| RlError::Checkpoint(format!("the actor has no parameter `{name}`")))?;
    let t = p.var.as_tensor();
    let shape = t.dims().to_vec();
    let values = t
        .flatten_all()?
        .to_dtype(candle_core::DType::F32)?
        .to_vec1::<f32>()?;
    Ok((values, shape))
}

/// Reorders an LSTM weight from pdwlab's layout, `[in, 4H]` with the
/// gates as column blocks i, f, g, o (PyTorch's order), to ONNX's
/// `[4H, in]` with the gates as row blocks i, o, f, c.
fn onnx_gates(w: &[f32], input: usize, hidden: usize) -> Vec<f32> {
    // ONNX gate k takes pdwlab's gate ORDER[k].
    const ORDER: [usize; 4] = [0, 3, 1, 2];
    let mut out = Vec::with_capacity(w.len());
    for g in ORDER {
        for j in 0..hidden {
            for k in 0..input {
                out.push(w[k * 4 * hidden + g * hidden + j]);
            }
        }
    }
    out
}

/// The actor of `policy` as an ONNX model (bytes of a `.onnx` file), with
/// `metadata` as its `metadata_props`.
///
/// Inputs: `obs` [batch, obs_dim] (the raw observation, as the environment
/// stacks it); for an LSTM also `h_in` and `c_in` [1, batch, H]. Outputs:
/// `actions` [batch, action_dim] (the mean action, before the action scale
/// and the default pose are applied), and `h_out`, `c_out` for an LSTM.
pub fn export(policy: &Policy, metadata: &[(String, String)]) -> Result<Vec<u8>> {
    use prost::Message;
    let (n_obs, n_act) = (policy.obs_dim(), policy.action_dim());
    let mut nodes = Vec::new();
    let mut inits = Vec::new();
    let mut inputs = vec![value_info(
        "obs",
        &[Dim::Batch, Dim::Fixed(n_obs)],
        "the observation as the environment stacks it, not normalised",
    )];
    let mut outputs = vec![value_info(
        "actions",
        &[Dim::Batch, Dim::Fixed(n_act)],
        "mean action; joint target = default pose + action scale × action",
    )];
    let mut x = "obs".to_string();
    if let Some(norm) = policy.obs_norm() {
        // The same numbers as `Normalizer::apply`: μ and σ + 0.01.
        let mean: Vec<f32> = norm.mean.iter().map(|m| *m as f32).collect();
        let scale: Vec<f32> = norm.var.iter().map(|v| (v.sqrt() + 1e-2) as f32).collect();
        inits.push(tensor("obs_mean", &[n_obs], &mean));
        inits.push(tensor("obs_scale", &[n_obs], &scale));
        nodes.push(node(
            "Sub",
            "normalise_centre",
            &["obs", "obs_mean"],
            &["obs_centred"],
        ));
        nodes.push(node(
            "Div",
            "normalise_scale",
            &["obs_centred", "obs_scale"],
            &["obs_normalised"],
        ));
        x = "obs_normalised".into();
    }
    if let Some(hidden) = policy.actor().recurrent_size() {
        let (w_ih, _) = param(policy, "actor.lstm.w_ih")?;
        let (w_hh, _) = param(policy, "actor.lstm.w_hh")?;
        let (b, _) = param(policy, "actor.lstm.b")?;
        inits.push(tensor(
            "lstm_w",
            &[1, 4 * hidden, n_obs],
            &onnx_gates(&w_ih, n_obs, hidden),
        ));
        inits.push(tensor(
            "lstm_r",
            &[1, 4 * hidden, hidden],
            &onnx_gates(&w_hh, hidden, hidden),
        ));
        // ONNX has W_b and R_b; pdwlab's one bias is their sum.
        let mut bias = onnx_gates(&b, 1, hidden);
        bias.extend(std::iter::repeat_n(0.0, 4 * hidden));
        inits.push(tensor("lstm_b", &[1, 8 * hidden], &bias));
        for (name, doc) in [
            (
                "h_in",
                "LSTM hidden state: zeros at an episode's start, then h_out",
            ),
            (
                "c_in",
                "LSTM cell state: zeros at an episode's start, then c_out",
            ),
        ] {
            inputs.push(value_info(
                name,
                &[Dim::Fixed(1), Dim::Batch, Dim::Fixed(hidden)],
                doc,
            ));
        }
        for (name, doc) in [
            ("h_out", "LSTM hidden state after this step"),
            ("c_out", "LSTM cell state after this step"),
        ] {
            outputs.push(value_info(
                name,
                &[Dim::Fixed(1), Dim::Batch, Dim::Fixed(hidden)],
                doc,
            ));
        }
        let mut unsq = node("Unsqueeze", "one_step_sequence", &[&x], &["lstm_x"]);
        unsq.attribute.push(ints_attr("axes", &[0]));
        nodes.push(unsq);
        let mut lstm = node(
            "LSTM",
            "lstm",
            &["lstm_x", "lstm_w", "lstm_r", "lstm_b", "", "h_in", "c_in"],
            &["lstm_y", "h_out", "c_out"],
        );
        lstm.attribute.push(int_attr("hidden_size", hidden as i64));
        nodes.push(lstm);
        let mut sq = node("Squeeze", "lstm_output", &["h_out"], &["lstm_h"]);
        sq.attribute.push(ints_attr("axes", &[0]));
        nodes.push(sq);
        x = "lstm_h".into();
    }
    let layers = policy
        .actor()
        .params("actor")
        .iter()
        .filter(|p| p.name.ends_with(".w") && !p.name.contains("lstm"))
        .count();
    for i in 0..layers {
        let (w, w_shape) = param(policy, &format!("actor.{i}.w"))?;
        let (b, b_shape) = param(policy, &format!("actor.{i}.b"))?;
        let (wn, bn) = (format!("layer{i}_w"), format!("layer{i}_b"));
        inits.push(tensor(&wn, &w_shape, &w));
        inits.push(tensor(&bn, &b_shape, &b));
        let last = i + 1 == layers;
        let pre = if last {
            "actions".to_string()
        } else {
            format!("layer{i}_pre")
        };
        // Gemm: x W + b, W stored [in, out] as pdwlab keeps it.
        nodes.push(node("Gemm", &format!("layer{i}"), &[&x, &wn, &bn], &[&pre]));
        if last {
            break;
        }
        let act = format!("layer{i}_out");
        let mut elu = node("Elu", &format!("layer{i}_elu"), &[&pre], &[&act]);
        elu.attribute.push(float_attr("alpha", 1.0));
        nodes.push(elu);
        x = act;
    }
    let model = ModelProto {
        ir_version: IR_VERSION,
        producer_name: "pdwlab".into(),
        producer_version: env!("CARGO_PKG_VERSION").into(),
        doc_string: "The actor of a pdwlab policy (mean action)".into(),
        graph: Some(GraphProto {
            node: nodes,
            name: "actor".into(),
            initializer: inits,
            doc_string: String::new(),
            input: inputs,
            output: outputs,
        }),
        opset_import: vec![OperatorSetIdProto {
            domain: String::new(),
            version: OPSET,
        }],
        metadata_props: metadata
            .iter()
            .map(|(k, v)| StringStringEntryProto {
                key: k.clone(),
                value: v.clone(),
            })
            .collect(),
    };
    Ok(model.encode_to_vec())
}

/// Reads a model written by [`export`] (or any ONNX file) as far as these
/// messages go: its metadata, inputs and outputs.
pub fn read(bytes: &[u8]) -> Result<ModelProto> {
    use prost::Message;
    ModelProto::decode(bytes).map_err(|e| RlError::Checkpoint(format!("not an ONNX model: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lstm_gates_move_to_onnx_order() {
        // input 1, hidden 1: columns i f g o → rows i o f c.
        assert_eq!(
            onnx_gates(&[1.0, 2.0, 3.0, 4.0], 1, 1),
            vec![1.0, 4.0, 2.0, 3.0]
        );
        // input 2, hidden 1: row k of [in, 4H] is input k.
        let w = [1.0, 2.0, 3.0, 4.0, 10.0, 20.0, 30.0, 40.0];
        assert_eq!(
            onnx_gates(&w, 2, 1),
            vec![1.0, 10.0, 4.0, 40.0, 2.0, 20.0, 3.0, 30.0]
        );
    }
}
