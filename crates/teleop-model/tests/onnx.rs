//! ONNX controllers (feature `onnx`) against onnxruntime's outputs on the
//! fixtures `tests/fixtures/onnx` (written by its `export.py` from
//! `torch.onnx.export`): the paper's network through the fast path, a graph
//! that is not a chain through tract, a point predictor; and bad files.
#![cfg(feature = "onnx")]
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers

use std::path::{Path, PathBuf};

use tract_onnx::prelude::Framework;

use teleop_model::{
    Error, LoadOptions, OnnxController, OnnxEngine, OutputLayout, Predictor, PredictorKind,
    QuantileOutput,
};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures/onnx")
        .join(name)
}

/// The fixture's inputs and onnxruntime's outputs (one list per graph output).
fn reference(name: &str) -> (Vec<Vec<f64>>, Vec<Vec<Vec<f64>>>) {
    let text = std::fs::read_to_string(fixture(&format!("{name}.json"))).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let rows = |x: &serde_json::Value| -> Vec<Vec<f64>> {
        x.as_array()
            .unwrap()
            .iter()
            .map(|r| {
                r.as_array()
                    .unwrap()
                    .iter()
                    .map(|f| f.as_f64().unwrap())
                    .collect()
            })
            .collect()
    };
    let outputs = v["outputs"].as_array().unwrap().iter().map(rows).collect();
    (rows(&v["inputs"]), outputs)
}

/// Every output of `net` on the fixture's inputs within `rel` of onnxruntime's,
/// relative to the largest output of the row.
fn agrees(net: &OnnxController, name: &str, rel: f64) -> usize {
    let (inputs, outputs) = reference(name);
    let d = net.dims();
    let mut scratch = Default::default();
    let mut out = QuantileOutput::default();
    for (k, x) in inputs.iter().enumerate() {
        net.predict_into(&x[..d.state], &x[d.state..], &mut scratch, &mut out)
            .unwrap();
        let ours: Vec<f64> = match net.kind() {
            PredictorKind::Point => out.mean.clone(),
            _ => [&out.lower[..], &out.mean[..], &out.upper[..]].concat(),
        };
        // Relative to the row's scale: an output near zero is a difference of
        // larger terms and carries their f32 rounding (summation order differs).
        let scale = outputs[0][k].iter().fold(0.0f64, |m, b| m.max(b.abs()));
        for (j, (a, b)) in ours.iter().zip(&outputs[0][k]).enumerate() {
            assert!(
                (a - b).abs() <= rel * scale,
                "{name} row {k} output {j}: ours {a}, onnxruntime {b}"
            );
        }
    }
    inputs.len()
}

#[test]
fn the_papers_network_takes_the_fast_path_and_agrees_with_onnxruntime() {
    let net = OnnxController::load(&fixture("goal_acqr.onnx")).unwrap();
    assert!(net.is_native(), "a chain of Gemm, erf-GELU and Tanh");
    assert_eq!(
        (net.dims().state, net.dims().input, net.dims().action),
        (7, 2, 7)
    );
    assert_eq!(net.kind(), PredictorKind::Quantile);
    assert_eq!(agrees(&net, "goal_acqr", 1e-5), 200);
    // The same weights as the authors' safetensors copy, bit for bit, when it is here.
    let st = Path::new(env!("CARGO_MANIFEST_DIR")).join(
        "../../../shared/paper-data/models/7dof_goal_latent_prefs_acqr/epoch_final.safetensors",
    );
    if st.is_file() {
        let q = teleop_model::QuantileController::load(&st).unwrap();
        let (inputs, _) = reference("goal_acqr");
        let (mut a, mut b) = (QuantileOutput::default(), QuantileOutput::default());
        let (mut sa, mut sb) = (Default::default(), Default::default());
        for x in &inputs {
            net.predict_into(&x[..7], &x[7..], &mut sa, &mut a).unwrap();
            q.predict_into(&x[..7], &x[7..], &mut sb, &mut b).unwrap();
            assert_eq!(a, b, "fast path = our paper network, bit for bit");
        }
    }
}

#[test]
fn a_graph_that_is_not_a_chain_runs_with_tract() {
    let net = OnnxController::load(&fixture("residual.onnx")).unwrap();
    assert!(
        matches!(net.engine(), OnnxEngine::Tract(_)),
        "LayerNorm and a skip"
    );
    assert_eq!(net.dims().action, 7);
    assert_eq!(agrees(&net, "residual", 1e-5), 200);
}

#[test]
fn a_point_predictor_is_read_from_its_mean_output() {
    let net = OnnxController::load(&fixture("point.onnx")).unwrap();
    assert_eq!(net.kind(), PredictorKind::Point);
    assert!(net.is_native());
    assert_eq!(agrees(&net, "point", 1e-5), 200);
}

#[test]
fn bad_files_and_layouts_are_errors_naming_the_file_and_the_graph() {
    let dir = tempfile::tempdir().unwrap();
    let good = std::fs::read(fixture("goal_acqr.onnx")).unwrap();
    for (name, bytes) in [
        ("truncated.onnx", good[..good.len() / 3].to_vec()),
        ("empty.onnx", Vec::new()),
        ("text.onnx", b"not an onnx model at all".to_vec()),
    ] {
        let p = dir.path().join(name);
        std::fs::write(&p, bytes).unwrap();
        let err = OnnxController::load(&p).unwrap_err();
        assert!(
            matches!(err, Error::Onnx { .. } | Error::OnnxGraph { .. }),
            "{name}: {err:?}"
        );
        assert!(err.to_string().contains(name), "{err}");
    }
    // An op tract does not know (the residual graph's LayerNormalization, renamed).
    let mut unknown = tract_onnx::onnx()
        .proto_model_for_path(fixture("residual.onnx"))
        .unwrap();
    for n in &mut unknown.graph.as_mut().unwrap().node {
        if n.op_type == "LayerNormalization" {
            n.op_type = "NoSuchNorm".into();
        }
    }
    let p = dir.path().join("unknown-op.onnx");
    std::fs::write(&p, prost::Message::encode_to_vec(&unknown)).unwrap();
    let err = OnnxController::load(&p).unwrap_err().to_string();
    assert!(
        err.contains("NoSuchNorm") && err.contains("unknown-op.onnx"),
        "{err}"
    );
    // Outputs that follow no convention, and a missing S/L split, name the graph's values.
    let proto = tract_onnx::onnx()
        .proto_model_for_path(fixture("point.onnx"))
        .unwrap();
    let mut two = proto.clone();
    let g = two.graph.as_mut().unwrap();
    let extra = g.output[0].clone();
    g.output.push(extra);
    let mut no_dims = proto.clone();
    no_dims.metadata_props.clear();
    for (name, m, needle) in [
        (
            "two.onnx",
            two,
            "one output ([lower | mean | upper], or a point) or three",
        ),
        ("nodims.onnx", no_dims, "gives no state_dim and input_dim"),
    ] {
        let p = dir.path().join(name);
        std::fs::write(&p, prost::Message::encode_to_vec(&m)).unwrap();
        let err = OnnxController::load(&p).unwrap_err().to_string();
        assert!(err.contains(needle) && err.contains(name), "{err}");
    }
    // A split that contradicts the metadata names where it came from.
    let flags = |s, l| LoadOptions {
        state_dim: Some(s),
        input_dim: Some(l),
        source: "--state-dim/--input-dim",
        output: None,
    };
    let err = OnnxController::load_with(&fixture("goal_acqr.onnx"), &flags(7, 3))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("--state-dim/--input-dim give state 7 + input 3")
            && err.contains("metadata says 7 + 2"),
        "{err}"
    );
    // A wrong-width call is a typed error, never a panic.
    let net = OnnxController::load(&fixture("residual.onnx")).unwrap();
    let mut out = QuantileOutput::default();
    assert!(
        net.predict_into(&[0.0; 6], &[0.0; 2], &mut Default::default(), &mut out)
            .is_err()
    );
    assert!(
        net.predict_into(&[f64::NAN; 7], &[0.0; 2], &mut Default::default(), &mut out)
            .is_err()
    );
}

/// `point.onnx` with its metadata cleared and its one output renamed from
/// `mean`: what `torch.onnx.export` writes for a point predictor.
fn bare_point(dir: &std::path::Path, name: &str) -> std::path::PathBuf {
    let mut proto = tract_onnx::onnx()
        .proto_model_for_path(fixture("point.onnx"))
        .unwrap();
    proto.metadata_props.clear();
    let g = proto.graph.as_mut().unwrap();
    let old = g.output[0].name.clone();
    for n in &mut g.node {
        for o in &mut n.output {
            if *o == old {
                *o = "output".into();
            }
        }
    }
    g.output[0].name = "output".into();
    let p = dir.join(name);
    std::fs::write(&p, prost::Message::encode_to_vec(&proto)).unwrap();
    p
}

#[test]
fn an_exported_graph_without_metadata_takes_its_split_from_the_caller() {
    let dir = tempfile::tempdir().unwrap();
    let p = bare_point(dir.path(), "exported.onnx");
    let err = OnnxController::load(&p).unwrap_err().to_string();
    assert!(
        err.contains("gives no state_dim and input_dim") && err.contains("--state-dim"),
        "{err}"
    );
    let given = |s: Option<usize>, l: Option<usize>| LoadOptions {
        state_dim: s,
        input_dim: l,
        source: "the recording's columns",
        output: None,
    };
    for options in [
        given(Some(7), Some(2)),
        given(Some(7), None),
        given(None, Some(2)),
    ] {
        let net = OnnxController::load_with(&p, &options).unwrap();
        assert_eq!((net.dims().state, net.dims().input), (7, 2), "{options:?}");
    }
    let err = OnnxController::load_with(&p, &given(Some(7), Some(3)))
        .unwrap_err()
        .to_string();
    assert!(err.contains("is not the input's width 9"), "{err}");
}

#[test]
fn one_output_whose_width_is_not_3a_is_a_point_predictor() {
    let dir = tempfile::tempdir().unwrap();
    let p = bare_point(dir.path(), "seven.onnx");
    let split = LoadOptions {
        state_dim: Some(7),
        input_dim: Some(2),
        ..LoadOptions::default()
    };
    let net = OnnxController::load_with(&p, &split).unwrap();
    assert_eq!(net.kind(), PredictorKind::Point);
    assert_eq!(net.dims().action, 7);
    assert!(!net.output_guessed());
    assert_eq!(agrees(&net, "point", 1e-5), 200);
}

#[test]
fn a_3a_wide_output_is_read_as_quantiles_unless_told_and_says_so() {
    // goal_acqr.onnx: one 21-wide output and no `output` metadata.
    let guessed = OnnxController::load(&fixture("goal_acqr.onnx")).unwrap();
    assert_eq!(guessed.kind(), PredictorKind::Quantile);
    assert!(guessed.output_guessed());
    let told = |output| LoadOptions {
        output: Some(output),
        ..LoadOptions::default()
    };
    let quantile =
        OnnxController::load_with(&fixture("goal_acqr.onnx"), &told(OutputLayout::Quantile))
            .unwrap();
    assert!(!quantile.output_guessed());
    let point =
        OnnxController::load_with(&fixture("goal_acqr.onnx"), &told(OutputLayout::Point)).unwrap();
    assert_eq!(
        (point.kind(), point.dims().action),
        (PredictorKind::Point, 21)
    );
}
