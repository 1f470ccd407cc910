//! The `pr3` binary on bad input: a clear error naming the file, a non-zero exit,
//! and nothing half-written.

use std::path::Path;
use std::process::Command;

fn pr3(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_pr3")).args(args).output().expect("pr3 runs");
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
    assert!(err.contains("mask.png") && err.contains("mask is empty"), "{err}");
    assert!(!model.exists(), "no model folder after a failed run");

    let (ok, _, err) = pr3(&["train", "--dataset", "/nonexistent/data", "--out", &model_arg]);
    assert!(!ok && err.contains("/nonexistent/data") && err.contains("not found"), "{err}");

    toy(Path::new(&data));
    std::fs::write(Path::new(&data).join("annotated/label.json"), b"{oops").unwrap();
    let (ok, _, err) = pr3(&["train", "--dataset", &data, "--out", &model_arg]);
    assert!(!ok && err.contains("label.json") && err.contains("does not parse"), "{err}");

    // A non-image among the unlabeled images is found before any training step.
    toy(Path::new(&data));
    std::fs::write(Path::new(&data).join("unlabeled/000001.png"), b"not an image").unwrap();
    let (ok, _, err) = pr3(&["train", "--dataset", &data, "--out", &model_arg]);
    assert!(!ok && err.contains("000001.png") && err.contains("not a readable image"), "{err}");
    assert!(!model.exists(), "no model folder after a failed run");
}

#[test]
fn predict_and_eval_refuse_bad_files() {
    let tmp = tempfile::tempdir().unwrap();
    let missing_model = tmp.path().join("no-model").to_string_lossy().into_owned();
    let (ok, _, err) = pr3(&["predict", "--model", &missing_model, "--images", "x.png"]);
    assert!(!ok && err.contains("no-model") && err.contains("model folder not found"), "{err}");
    let (ok, _, err) = pr3(&["eval", "--model", &missing_model, "--dataset", "."]);
    assert!(!ok && err.contains("model folder not found"), "{err}");
    // libtorch needs at least one thread; zero is refused by name, not passed on.
    for (command, input) in [("eval", "--dataset"), ("predict", "--images")] {
        let (ok, _, err) = pr3(&[command, "--model", &missing_model, input, ".", "--torch-threads", "0"]);
        assert!(!ok && err.contains("--torch-threads") && err.contains("'0'"), "{command}: {err}");
    }
}

/// An untrained but complete model folder for the toy data set (no training steps).
fn untrained_model(data: &Path, out: &Path) {
    pr3_testkit::untrained_toy_model(data, 1, out)
}

#[test]
fn predict_writes_native_csv_and_refuses_non_images() {
    let tmp = tempfile::tempdir().unwrap();
    let data = toy(&tmp.path().join("toy"));
    let model = tmp.path().join("model");
    untrained_model(Path::new(&data), &model);
    let model = model.to_string_lossy().into_owned();
    let good = format!("{data}/test/000000.png");
    let preds = tmp.path().join("preds.csv");
    let preds_arg = preds.to_string_lossy().into_owned();

    let bad = tmp.path().join("notes.txt");
    std::fs::write(&bad, "not an image").unwrap();
    let (ok, _, err) =
        pr3(&["predict", "--model", &model, "--images", &good, bad.to_str().unwrap(), "--out", &preds_arg]);
    assert!(!ok && err.contains("notes.txt") && err.contains("not a readable image"), "{err}");
    assert!(!preds.exists(), "no predictions file after a failed run");

    let (ok, _, err) = pr3(&["predict", "--model", &model, "--images", &good, "--out", &preds_arg]);
    assert!(ok, "{err}");
    let text = std::fs::read_to_string(&preds).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "file,u,v,theta_deg");
    assert!(lines[1].starts_with("000000.png,"), "{}", lines[1]);
    assert_eq!(lines.len(), 2);

    let (ok, out, err) = pr3(&["eval", "--model", &model, "--dataset", &data, "--json"]);
    assert!(ok, "{err}");
    assert_eq!(out.lines().count(), 1, "exactly one line: {out}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    for key in ["ape", "aae", "sr", "n", "fps"] {
        assert!(v.get(key).is_some_and(|x| x.is_number()), "{key} missing in {out}");
    }
    assert_eq!(v["n"], 2);

    // In words, a second line says how many poses the acceptance would not act on,
    // and --details names the angle margin, the part score and the doubt per image.
    let details = tmp.path().join("details.csv");
    let (ok, out, err) = pr3(&["eval", "--model", &model, "--dataset", &data, "--details", details.to_str().unwrap()]);
    assert!(ok, "{err}");
    let second = out.lines().nth(1).unwrap_or_default();
    assert!(second.starts_with("doubtful: ") && second.contains(" of 2 (score < 0.45"), "{out}");
    let header = std::fs::read_to_string(&details).unwrap().lines().next().unwrap_or_default().to_owned();
    assert!(
        header.ends_with(",align_score,angle_margin,part_score,twin_margin,position_margin,scale,bare_share,doubt"),
        "{header}"
    );

    // The untrained network alone is lost; its template alignment finds the
    // object. (Position only: the toy arrow's faint head leaves its angle nearly
    // 180° ambiguous.)
    let (ok, out, err) = pr3(&["eval", "--model", &model, "--dataset", &data, "--json", "--no-align"]);
    assert!(ok, "{err}");
    let network: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    let (aligned_ape, network_ape) = (v["ape"].as_f64().unwrap(), network["ape"].as_f64().unwrap());
    assert!(aligned_ape < 2.0 && network_ape > 3.0 * aligned_ape, "{network} vs {v}");
}

#[test]
fn calibrate_rewrites_the_parallax_and_refuses_models_without_alignment() {
    let tmp = tempfile::tempdir().unwrap();
    let data = toy(&tmp.path().join("toy"));
    let model = tmp.path().join("model");
    untrained_model(Path::new(&data), &model);
    let config = model.join("config.json");
    let mut checkpoint: serde_json::Value = serde_json::from_slice(&std::fs::read(&config).unwrap()).unwrap();
    checkpoint["align"]["parallax"]["gamma"] = serde_json::json!([0.5, 0.5]);
    std::fs::write(&config, checkpoint.to_string()).unwrap();

    let model_arg = model.to_string_lossy().into_owned();
    let (ok, _, err) = pr3(&["calibrate", "--model", &model_arg, "--dataset", &data]);
    assert!(ok, "{err}");
    assert!(err.contains("parallax: gamma"), "{err}");
    let rewritten: serde_json::Value = serde_json::from_slice(&std::fs::read(&config).unwrap()).unwrap();
    let gamma = rewritten["align"]["parallax"]["gamma"].as_array().unwrap();
    assert!(gamma.iter().all(|g| g.as_f64().unwrap().abs() < 0.1), "refitted: {gamma:?}");
    assert!(!model.join("config.json.partial").exists());

    checkpoint["align"] = serde_json::Value::Null;
    std::fs::write(&config, checkpoint.to_string()).unwrap();
    let (ok, _, err) = pr3(&["calibrate", "--model", &model_arg, "--dataset", &data]);
    assert!(!ok && err.contains("does not align"), "{err}");
}
