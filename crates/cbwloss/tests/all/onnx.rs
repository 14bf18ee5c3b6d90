//! `cbw export --format onnx` (issue 44): the model's structure, read back with ONNX's own
//! protocol buffers. Its numbers are checked by onnxruntime in `.ci/run` when Python is
//! present (`.ci/onnx_check.py`: within 1e-4 relative of `cbw infer depth`).

use burn_store::ModuleSnapshot;
use cbwloss::{
    interop::{
        monodepth2::torch_name,
        onnx::{depth_net_model, proto, IR_VERSION, OPSET},
    },
    models::{Backbone, DepthNetConfig},
};
use prost::Message;

use crate::common::Inner;

fn dims(v: &proto::ValueInfoProto) -> Vec<String> {
    use proto::{tensor_shape_proto::dimension::Value, type_proto};
    let Some(type_proto::Value::TensorType(t)) = v.r#type.as_ref().and_then(|t| t.value.as_ref())
    else {
        panic!("not a tensor: {v:?}");
    };
    t.shape
        .as_ref()
        .expect("shape")
        .dim
        .iter()
        .map(|d| match &d.value {
            Some(Value::DimValue(n)) => n.to_string(),
            Some(Value::DimParam(p)) => p.clone(),
            None => "?".into(),
        })
        .collect()
}

/// Asserts that initialiser `name` holds the module tensor's values bit for bit; returns it.
fn same_values<'a>(
    inits: &std::collections::HashMap<&str, &'a proto::TensorProto>,
    name: &str,
    tensor: &burn_store::TensorSnapshot,
) -> &'a proto::TensorProto {
    let t = inits
        .get(name)
        .unwrap_or_else(|| panic!("no initialiser `{name}`"));
    let want: Vec<u8> = tensor
        .to_data()
        .expect("data")
        .to_vec::<f32>()
        .expect("f32")
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    assert_eq!(t.raw_data.as_deref(), Some(want.as_slice()), "{name}");
    t
}

#[test]
fn the_onnx_depth_net_has_the_checkpoints_weights_a_dynamic_batch_and_opset_17() {
    for (backbone, convs) in [(Backbone::Resnet18, 20 + 13), (Backbone::Resnet50, 53 + 13)] {
        let net = DepthNetConfig { backbone }.init::<Inner>(&Default::default());
        let model = depth_net_model(
            &net,
            backbone,
            (64, 128),
            true,
            &[("cbw.extra", "x".into())],
        )
        .expect("exports");
        // What a runtime reads: the encoded bytes.
        let model = proto::ModelProto::decode(model.encode_to_vec().as_slice()).expect("decodes");
        assert_eq!(model.ir_version, Some(IR_VERSION));
        assert_eq!(model.opset_import.len(), 1);
        assert_eq!(model.opset_import[0].version, Some(OPSET));
        let graph = model.graph.as_ref().expect("graph");
        assert_eq!(graph.input.len(), 1);
        assert_eq!(graph.input[0].name.as_deref(), Some("image"));
        assert_eq!(dims(&graph.input[0]), ["N", "3", "64", "128"]);
        let outputs: Vec<(String, Vec<String>)> = graph
            .output
            .iter()
            .map(|o| (o.name.clone().unwrap_or_default(), dims(o)))
            .collect();
        assert_eq!(
            outputs,
            [
                ("depth".to_string(), vec!["N", "1", "64", "128"]),
                ("depth_1".to_string(), vec!["N", "1", "32", "64"]),
                ("depth_2".to_string(), vec!["N", "1", "16", "32"]),
            ]
            .map(|(n, d)| (n, d.into_iter().map(String::from).collect::<Vec<_>>()))
        );
        // Every DepthNet tensor is an initialiser under its monodepth2 name, bit for bit.
        let inits: std::collections::HashMap<&str, &proto::TensorProto> = graph
            .initializer
            .iter()
            .map(|t| (t.name.as_deref().unwrap_or_default(), t))
            .collect();
        let params = net.collect(None, None, false);
        for s in &params {
            let name = torch_name(&s.full_path()).expect("a monodepth2 name");
            let t = same_values(&inits, &name, s);
            let shape: Vec<i64> = s.shape.iter().map(|&d| d as i64).collect();
            assert_eq!(t.dims, shape, "{name}");
        }
        // Only the constants beside them (normalisation, depth formula, pads, scales).
        assert_eq!(graph.initializer.len(), params.len() + 6);
        // Every node's inputs exist before it (topological order) and only known ops appear.
        let mut known: std::collections::HashSet<String> =
            inits.keys().map(|k| k.to_string()).collect();
        known.insert("image".into());
        known.insert(String::new()); // Resize's absent `roi`
        let ops = [
            "Sub",
            "Div",
            "Conv",
            "BatchNormalization",
            "Relu",
            "MaxPool",
            "Add",
            "Pad",
            "Elu",
            "Resize",
            "Concat",
            "Sigmoid",
            "Mul",
            "Reciprocal",
        ];
        let mut conv_count = 0;
        for n in &graph.node {
            let op = n.op_type.as_deref().unwrap_or_default();
            assert!(ops.contains(&op), "op {op}");
            conv_count += usize::from(op == "Conv");
            for i in &n.input {
                assert!(known.contains(i), "{op} reads `{i}` before it is computed");
            }
            known.extend(n.output.iter().cloned());
        }
        assert_eq!(conv_count, convs, "{backbone:?}");
        for o in ["depth", "depth_1", "depth_2"] {
            assert!(known.contains(o), "{o} is computed");
        }
        let meta: std::collections::HashMap<&str, &str> = model
            .metadata_props
            .iter()
            .map(|p| {
                (
                    p.key.as_deref().unwrap_or_default(),
                    p.value.as_deref().unwrap_or_default(),
                )
            })
            .collect();
        assert_eq!(meta["cbw.height"], "64");
        assert_eq!(meta["cbw.width"], "128");
        assert_eq!(meta["cbw.backbone"], backbone.name());
        assert_eq!(meta["cbw.extra"], "x");
        assert!(meta["cbw.normalisation"].contains("0.45") && meta["cbw.depth"].contains("10"));
    }
}

#[test]
fn a_size_depth_net_cannot_take_is_refused() {
    let net = DepthNetConfig {
        backbone: Backbone::Resnet18,
    }
    .init::<Inner>(&Default::default());
    let err = depth_net_model(&net, Backbone::Resnet18, (60, 128), false, &[])
        .expect_err("60 is no multiple of 32")
        .to_string();
    assert!(err.contains("multiples of 32"), "{err}");
}

#[test]
fn the_onnx_camera_net_gives_vectors_and_4x4_poses_per_reference_for_every_variant() {
    use cbwloss::{
        interop::onnx::camera_net_model,
        models::pose_net::{CameraNetConfig, PoseInit, PoseNetKind},
    };
    for (kind, num_refs, convs) in [
        (PoseNetKind::Pn7, 2, 8),
        (PoseNetKind::Pn7Gn, 4, 8),
        (PoseNetKind::Resnet18, 2, 20 + 4),
    ] {
        let net = CameraNetConfig {
            kind,
            num_refs,
            init: PoseInit::Xavier,
        }
        .init::<Inner>(&Default::default());
        let model = camera_net_model(&net, kind, (64, 128), &[]).expect("exports");
        let model = proto::ModelProto::decode(model.encode_to_vec().as_slice()).expect("decodes");
        assert_eq!(model.opset_import[0].version, Some(OPSET));
        let graph = model.graph.as_ref().expect("graph");
        let c = (3 * (num_refs + 1)).to_string();
        assert_eq!(dims(&graph.input[0]), ["N", c.as_str(), "64", "128"]);
        let r = num_refs.to_string();
        let outputs: Vec<(String, Vec<String>)> = graph
            .output
            .iter()
            .map(|o| (o.name.clone().unwrap_or_default(), dims(o)))
            .collect();
        assert_eq!(outputs[0].0, "pose_vectors");
        assert_eq!(outputs[0].1, ["N", r.as_str(), "6"]);
        assert_eq!(outputs[1].0, "poses");
        assert_eq!(outputs[1].1, ["N", r.as_str(), "4", "4"]);
        // Every CameraNet tensor is there with its values (GroupNorm's affine as [C, 1, 1]).
        let inits: std::collections::HashMap<&str, &proto::TensorProto> = graph
            .initializer
            .iter()
            .map(|t| (t.name.as_deref().unwrap_or_default(), t))
            .collect();
        for s in net.collect(None, None, false) {
            let path = s.full_path();
            let name = if path.starts_with("encoder.") {
                torch_name(&path).expect("torchvision name")
            } else {
                path.clone()
            };
            same_values(&inits, &name, &s);
        }
        let mut known: std::collections::HashSet<String> =
            inits.keys().map(|k| k.to_string()).collect();
        known.insert("frames".into());
        let mut conv_count = 0;
        for n in &graph.node {
            conv_count += usize::from(n.op_type.as_deref() == Some("Conv"));
            for i in &n.input {
                assert!(
                    known.contains(i),
                    "{:?} reads `{i}` before it is computed",
                    n.op_type
                );
            }
            known.extend(n.output.iter().cloned());
        }
        assert_eq!(conv_count, convs, "{kind:?}");
        assert!(known.contains("pose_vectors") && known.contains("poses"));
    }
}
