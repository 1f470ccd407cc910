//! The `pr3` binary on bad input: a clear error naming the file, a non-zero exit,
//! and nothing half-written.

use std::path::Path;
use std::process::Command;

fn pr3(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_pr3"))
        .args(args)
        .output()
        .expect("pr3 runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn toy(dir: &Path) -> String {
    pr3_synth::toy::write_toy_dataset(dir, 2, 2, 9).unwrap();
    dir.to_string_lossy().into_owned()
}

#[test]
fn train_refuses_a_bad_data_set_and_writes_no_model() {
    let tmp = tempfile::tempdir().unwrap();
    let data = toy(&tmp.path().join("toy"));
    let model = tmp.path().join("model");
    let model_arg = model.to_string_lossy().into_owned();

    image::GrayImage::new(pr3_synth::toy::TOY_SIZE.0, pr3_synth::toy::TOY_SIZE.1)
        .save(Path::new(&data).join("annotated/mask.png"))
        .unwrap();
    let (ok, _, err) = pr3(&["train", "--dataset", &data, "--out", &model_arg]);
    assert!(!ok);
    assert!(
        err.contains("mask.png") && err.contains("mask is empty"),
        "{err}"
    );
    assert!(!model.exists(), "no model folder after a failed run");

    let (ok, _, err) = pr3(&[
        "train",
        "--dataset",
        "/nonexistent/data",
        "--out",
        &model_arg,
    ]);
    assert!(
        !ok && err.contains("/nonexistent/data") && err.contains("not found"),
        "{err}"
    );

    std::fs::write(
        Path::new(&data).join("unlabeled/000000.png"),
        b"not an image",
    )
    .unwrap();
    std::fs::write(Path::new(&data).join("annotated/label.json"), b"{oops").unwrap();
    let (ok, _, err) = pr3(&["train", "--dataset", &data, "--out", &model_arg]);
    assert!(
        !ok && err.contains("label.json") && err.contains("does not parse"),
        "{err}"
    );
}

#[test]
fn predict_and_eval_refuse_bad_files() {
    let tmp = tempfile::tempdir().unwrap();
    let missing_model = tmp.path().join("no-model").to_string_lossy().into_owned();
    let (ok, _, err) = pr3(&["predict", "--model", &missing_model, "--images", "x.png"]);
    assert!(
        !ok && err.contains("no-model") && err.contains("model folder not found"),
        "{err}"
    );
    let (ok, _, err) = pr3(&["eval", "--model", &missing_model, "--dataset", "."]);
    assert!(!ok && err.contains("model folder not found"), "{err}");
}
