//! The integrator's path: the real `teach-store` binary driven by the real grpcurl
//! 1.8.6, with no .proto files (server reflection only): store the teach image,
//! create a recipe, update only its viewpoints, be told ABORTED on a stale update,
//! read it back; SIGTERM drains and exits 0.

use base64::Engine;
use pr3_testkit::process::{grpcurl, ServiceProcess};
use serde_json::{json, Value};
use std::path::Path;
use std::process::Command;

fn call(addr: &str, method: &str, body: &Value) -> Result<Value, String> {
    let (ok, out, err) =
        grpcurl(&["-plaintext", "-d", "@", addr, &format!("pr3.v1.TeachStore/{method}")], Some(&body.to_string()));
    if !ok {
        return Err(err);
    }
    Ok(serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out}")))
}

fn viewpoint(name: &str, x: f64) -> Value {
    json!({
        "name": name,
        "tcpPose": { "x": x, "y": -0.2, "z": 0.35, "rx": std::f64::consts::PI },
        "joints": [0.1, -1.4, 1.3, -1.4, -1.57, x],
    })
}

#[test]
fn grpcurl_teaches_a_recipe_by_reflection_alone() {
    let state = tempfile::tempdir().unwrap();
    let binary = Path::new(env!("CARGO_BIN_EXE_teach-store"));
    let mut service = ServiceProcess::start(binary, "teach-store", &[], state.path());
    let addr = service.addr.clone();

    let mut serving = false;
    for _ in 0..200 {
        let (_, out, _) = grpcurl(&["-plaintext", &addr, "grpc.health.v1.Health/Check"], None);
        if out.contains("\"SERVING\"") {
            serving = true;
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    assert!(serving, "SERVING within 10 s");
    let (ok, out, err) = grpcurl(&["-plaintext", &addr, "list"], None);
    assert!(ok, "{err}");
    assert!(out.lines().any(|l| l == "pr3.v1.TeachStore"), "{out}");
    assert!(!out.contains("PoseService"), "only what it serves: {out}");
    let (ok, out, _) = grpcurl(&["-plaintext", &addr, "describe", "pr3.v1.TeachStore"], None);
    assert!(ok && out.contains("rpc UpdateRecipe ( .pr3.v1.UpdateRecipeRequest )"), "{out}");

    let mut png = Vec::new();
    image::RgbImage::from_pixel(32, 24, image::Rgb([10, 200, 30]))
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .unwrap();
    let data = base64::engine::general_purpose::STANDARD.encode(&png);
    let stored = call(&addr, "PutImage", &json!({ "image": { "data": data } })).unwrap();
    let sha = stored["sha256"].as_str().unwrap().to_owned();
    assert_eq!((stored["width"].as_u64(), stored["height"].as_u64()), (Some(32), Some(24)));

    let recipe = json!({
        "object": "duck",
        "model": "duck@production",
        "minScore": 0.6,
        "window": { "maxOffsetM": 0.05, "maxAngleDeg": 180 },
        "calibration": { "k": [4444.4, 0, 0, -4444.4], "u0": 448, "v0": 300, "method": "by hand" },
        "measurement": viewpoint("P0", 0.4),
        "reference": { "u": 400.5, "v": 280, "thetaDeg": 12.5, "score": 0.9, "imageSha256": sha, "modelId": "sha256:00" },
        "viewpoints": [viewpoint("left", 0.3)],
    });
    let created = call(&addr, "CreateRecipe", &json!({ "name": "duck-line-3", "recipe": recipe })).unwrap();
    assert_eq!(created["revision"]["revision"], 1, "{created}");
    assert!(created["revision"].get("missing").is_none(), "complete: {created}");

    // Only the viewpoints change. grpcurl 1.8.6 takes a FieldMask found by
    // reflection as a plain message: {"paths": [...]}, snake_case.
    let views = json!({ "viewpoints": [viewpoint("left", 0.3), viewpoint("right", 0.5)] });
    let update = json!({ "name": "duck-line-3", "expectedRevision": 1, "recipe": views, "updateMask": { "paths": ["viewpoints"] }, "change": "added right" });
    let updated = call(&addr, "UpdateRecipe", &update).unwrap();
    assert_eq!(updated["revision"]["revision"], 2);
    assert_eq!(updated["revision"]["recipe"]["reference"]["imageSha256"], sha.as_str(), "kept: {updated}");
    let stale = call(&addr, "UpdateRecipe", &update).unwrap_err();
    assert!(stale.contains("Code: Aborted") && stale.contains("at revision 2"), "{stale}");

    let got = call(&addr, "GetRecipe", &json!({ "name": "duck-line-3" })).unwrap();
    let names: Vec<&str> = got["revision"]["recipe"]["viewpoints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["left", "right"]);
    let bad = call(&addr, "UpdateRecipe", &json!({ "name": "duck-line-3", "expectedRevision": 2, "recipe": { "minScore": 2 }, "updateMask": { "paths": ["min_score"] } }))
        .unwrap_err();
    assert!(bad.contains("Code: InvalidArgument") && bad.contains("recipe.min_score: 2 is not in [0, 1]"), "{bad}");

    let pid = service.child.id().to_string();
    assert!(Command::new("kill").args(["-TERM", &pid]).status().unwrap().success());
    assert!(service.child.wait().unwrap().success(), "exit 0 after SIGTERM");
}
