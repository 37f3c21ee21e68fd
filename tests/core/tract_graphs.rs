//! Export check, runtime side: every graph of the tiny fixture bundle loads, optimises and runs in
//! tract with a symbolic batch, and matches the PyTorch outputs stored in `graph_io.safetensors`
//! (written by `python -m rsmt_train.fixtures`).
use std::collections::BTreeMap;

use safetensors::SafeTensors;
use tract_onnx::prelude::*;

fn fixture(name: &str) -> Vec<u8> {
    std::fs::read(format!(
        "{}/tests/fixtures/{name}",
        env!("CARGO_MANIFEST_DIR")
    ))
    .expect("fixture")
}

fn f32s(t: &safetensors::tensor::TensorView) -> Vec<f32> {
    t.data()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect()
}

#[test]
fn every_graph_runs_in_tract_with_a_symbolic_batch_and_matches_pytorch() {
    let bundle = fixture("tiny.rsmt");
    let st = SafeTensors::deserialize(&bundle).unwrap();
    let io = fixture("graph_io.safetensors");
    let io = SafeTensors::deserialize(&io).unwrap();
    let mut checked = 0;
    for graph in ["style", "target", "step", "phase", "pae"] {
        let bytes = st.tensor(&format!("graph.{graph}")).unwrap();
        let model = tract_onnx::onnx()
            .model_for_read(&mut bytes.data())
            .unwrap()
            .into_optimized()
            .unwrap()
            .into_runnable()
            .unwrap();
        let mut inputs: BTreeMap<usize, Tensor> = BTreeMap::new();
        let names: Vec<String> = model
            .model()
            .input_outlets()
            .unwrap()
            .iter()
            .map(|o| model.model().node(o.node).name.clone())
            .collect();
        for (i, name) in names.iter().enumerate() {
            let t = io
                .tensor(&format!("{graph}.in.{name}"))
                .unwrap_or_else(|_| panic!("{graph}.in.{name}"));
            inputs.insert(i, Tensor::from_shape(t.shape(), &f32s(&t)).unwrap());
        }
        let out = model
            .run(inputs.into_values().map(|t| t.into_tvalue()).collect())
            .unwrap();
        let out_names: Vec<String> = model
            .model()
            .output_outlets()
            .unwrap()
            .iter()
            .map(|o| {
                model
                    .model()
                    .outlet_label(*o)
                    .map(|s| s.to_string())
                    .unwrap_or_else(|| model.model().node(o.node).name.clone())
            })
            .collect();
        for (t, name) in out.iter().zip(&out_names) {
            let want = io
                .tensor(&format!("{graph}.out.{name}"))
                .unwrap_or_else(|_| panic!("{graph}.out.{name}"));
            assert_eq!(t.shape(), want.shape(), "{graph}.{name} shape");
            let got = t
                .try_as_plain_ram()
                .and_then(|v| v.as_slice::<f32>())
                .unwrap();
            let want = f32s(&want);
            let err = got
                .iter()
                .zip(&want)
                .map(|(a, b)| ((a - b).abs() - 1e-5 * b.abs()).max(0.0))
                .fold(0.0f32, f32::max);
            assert!(err <= 2e-5, "{graph}.{name}: err {err}");
            checked += 1;
        }
    }
    assert_eq!(checked, 8 + 1 + 6 + 1 + 3);
}
