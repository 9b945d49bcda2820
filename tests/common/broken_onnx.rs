//! Doctored copies of the shipped UNet for the fail-safe tests, made by rewriting the weights in
//! the ONNX protobuf (tract's own `pb` types). Taken in with `#[path]` by the tests that need it,
//! each using some of the ways to break it.
#![allow(dead_code)]

use std::path::Path;

use prost::Message;
use tract_onnx::pb::{ModelProto, NodeProto, TensorProto};

/// How to break the model.
#[derive(Debug, Clone, Copy)]
pub enum Break {
    /// Every float weight NaN. (tract's ReLU and sigmoid turn NaN into finite numbers, so such a
    /// network gives finite nonsense: the UNet's load checks the weights themselves.)
    NanWeights,
    /// The network replaced by `sqrt(0.5 - red)`, same input and output: finite on the black
    /// start-up frame, NaN wherever a pixel's red is above half (tract's ReLU and sigmoid turn
    /// NaN into finite numbers, so the real architecture cannot carry a NaN to its output).
    NanOnLight,
}

const FLOAT: i32 = 1; // TensorProto.DataType.FLOAT

fn map_floats(t: &mut TensorProto, f: impl Fn(f32) -> f32) {
    if t.raw_data.is_empty() {
        for v in &mut t.float_data {
            *v = f(*v);
        }
    } else {
        for c in t.raw_data.chunks_exact_mut(4) {
            let v = f(f32::from_le_bytes([c[0], c[1], c[2], c[3]]));
            c.copy_from_slice(&v.to_le_bytes());
        }
    }
}

/// Writes `src` broken as `how` to `dst`.
pub fn break_unet(src: &Path, dst: &Path, how: Break) {
    let bytes = std::fs::read(src).unwrap();
    let mut model = ModelProto::decode(&bytes[..]).unwrap();
    let graph = model.graph.as_mut().expect("the model has a graph");
    match how {
        Break::NanWeights => {
            let mut n = 0;
            for t in graph.initializer.iter_mut().filter(|t| t.data_type == FLOAT) {
                map_floats(t, |_| f32::NAN);
                n += 1;
            }
            assert!(n > 0, "{} has no float initializers", src.display());
        }
        Break::NanOnLight => {
            let input = graph.input[0].name.clone();
            let output = graph.output[0].name.clone();
            let tensor = |name: &str, dims: Vec<i64>, values: &[f32]| TensorProto {
                name: name.into(),
                dims,
                data_type: FLOAT,
                raw_data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
                ..TensorProto::default()
            };
            let node = |op: &str, inputs: &[&str], out: &str| NodeProto {
                op_type: op.into(),
                name: out.into(),
                input: inputs.iter().map(|s| s.to_string()).collect(),
                output: vec![out.into()],
                ..NodeProto::default()
            };
            graph.initializer =
                vec![tensor("pick_red", vec![1, 3, 1, 1], &[1.0, 0.0, 0.0]), tensor("half", vec![], &[0.5])];
            graph.node = vec![
                node("Conv", &[&input, "pick_red"], "red"),
                node("Sub", &["half", "red"], "dark"),
                node("Sqrt", &["dark"], &output),
            ];
        }
    }
    std::fs::write(dst, model.encode_to_vec()).unwrap();
}
