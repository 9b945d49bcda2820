//! Doctored copies of the shipped UNet for the fail-safe and loader tests, made by rewriting the
//! ONNX protobuf (tract's own `pb` types): its weights, graph, input size or metadata. Taken in with `#[path]` by the tests that need it,
//! each using some of the ways to break it.
#![allow(dead_code)]

use std::path::Path;

use prost::Message;
use tract_onnx::pb::tensor_shape_proto::dimension::Value;
use tract_onnx::pb::type_proto::Value as TypeValue;
use tract_onnx::pb::{ModelProto, NodeProto, StringStringEntryProto, TensorProto, ValueInfoProto};

/// How to break the model.
#[derive(Debug, Clone, Copy)]
pub enum Break {
    /// Every float weight NaN. (tract's ReLU and sigmoid turn NaN into finite numbers, so such a
    /// network gives finite nonsense: the UNet's load checks the weights themselves.)
    NanWeights,
    /// The network replaced by `sqrt(0.5 - red)`, same input and output, seeing absolute colour
    /// (its `colour_input` metadata dropped): finite on the black start-up frame, NaN wherever a
    /// pixel's red is above half (tract's ReLU and sigmoid turn NaN into finite numbers, so the
    /// real architecture cannot carry a NaN to its output).
    NanOnLight,
    /// The input and output fixed at `width` x `height` (the shipped model's are free).
    FixedSize { width: i64, height: i64 },
    /// The `colour_input` metadata set to this value.
    Colour(&'static str),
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

fn fix_spatial_dims(info: &mut ValueInfoProto, width: i64, height: i64) {
    let Some(TypeValue::TensorType(t)) = info.r#type.as_mut().and_then(|t| t.value.as_mut()) else {
        panic!("{} is not a tensor", info.name)
    };
    let dims = &mut t.shape.as_mut().expect("a shape").dim;
    dims[2].value = Some(Value::DimValue(height));
    dims[3].value = Some(Value::DimValue(width));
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
        Break::FixedSize { width, height } => {
            fix_spatial_dims(&mut graph.input[0], width, height);
            fix_spatial_dims(&mut graph.output[0], width, height);
            graph.value_info.clear();
        }
        Break::Colour(value) => {
            model.metadata_props.retain(|e| e.key != "colour_input");
            model
                .metadata_props
                .push(StringStringEntryProto { key: "colour_input".into(), value: value.into() });
        }
    }
    if matches!(how, Break::NanOnLight) {
        model.metadata_props.retain(|e| e.key != "colour_input");
    }
    std::fs::write(dst, model.encode_to_vec()).unwrap();
}
