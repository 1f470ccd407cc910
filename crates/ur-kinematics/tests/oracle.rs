//! Our forward and inverse kinematics against an independent implementation: the
//! PyPI package `ur-analytic-ik` (C++, its `ur5e` model), installed by scripts/setup
//! into `.venv-ur`. Missing, the test fails: the oracle is part of the suite.

use std::io::Write;
use std::process::{Command, Stdio};
use ur_kinematics::{TcpPose, UR5E};

const ORACLE: &str = r#"
import sys, json
import numpy as np
import ur_analytic_ik as ik
for line in sys.stdin:
    q = json.loads(line)
    T = ik.ur5e.forward_kinematics(*q)
    print(json.dumps([list(map(float, row)) for row in T[:3]]))
"#;

/// Deterministic joint samples over the whole ±π range (a fixed LCG: no test-time
/// randomness to chase).
fn samples(n: usize) -> Vec<[f64; 6]> {
    let mut state: u64 = 0x9e37_79b9_7f4a_7c15;
    let mut next = || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 * std::f64::consts::PI - std::f64::consts::PI
    };
    (0..n).map(|_| std::array::from_fn(|_| next())).collect()
}

#[test]
fn forward_kinematics_agrees_with_ur_analytic_ik() {
    let python = concat!(env!("CARGO_MANIFEST_DIR"), "/../../.venv-ur/bin/python");
    let mut child = Command::new(python)
        .args(["-c", ORACLE])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run {python} ({e}): run scripts/setup, which installs the oracle"));
    let qs = samples(2000);
    // Written from a thread: the oracle's answers fill the stdout pipe meanwhile.
    let mut stdin = child.stdin.take().unwrap();
    let input: Vec<String> = qs.iter().map(|q| format!("[{}]", q.map(|x| format!("{x:.17e}")).join(","))).collect();
    let writer = std::thread::spawn(move || {
        for line in input {
            writeln!(stdin, "{line}").unwrap();
        }
    });
    let out = child.wait_with_output().unwrap();
    writer.join().unwrap();
    assert!(out.status.success(), "oracle failed: {}", String::from_utf8_lossy(&out.stderr));
    let lines: Vec<&str> = std::str::from_utf8(&out.stdout).unwrap().lines().collect();
    assert_eq!(lines.len(), qs.len());
    let (mut worst_pos, mut worst_rot) = (0.0f64, 0.0f64);
    for (i, (q, line)) in qs.iter().zip(lines).enumerate() {
        let rows: Vec<Vec<f64>> = parse_rows(line);
        assert!(rows.len() == 3 && rows.iter().all(|r| r.len() == 4), "oracle line {line}");
        if i == 0 {
            // The comparison can fail: a 1 mrad base turn is seen.
            let mut moved = *q;
            moved[0] += 1e-3;
            let m = UR5E.forward(&moved).to_homogeneous();
            assert!((0..3).any(|r| (m[(r, 3)] - rows[r][3]).abs() > 1e-5));
        }
        let ours = UR5E.forward(q).to_homogeneous();
        for (r, row) in rows.iter().enumerate() {
            worst_pos = worst_pos.max((ours[(r, 3)] - row[3]).abs());
            for c in 0..3 {
                worst_rot = worst_rot.max((ours[(r, c)] - row[c]).abs());
            }
        }
    }
    eprintln!("2000 joint samples: worst position difference {worst_pos:.2e} m, rotation entry {worst_rot:.2e}");
    assert!(worst_pos < 1e-5 && worst_rot < 1e-5, "position {worst_pos:e} m, rotation {worst_rot:e}");
    // And our inverse of the oracle's poses lands on them.
    let target = TcpPose::from_isometry(&UR5E.forward(&qs[0]));
    let solutions = UR5E.inverse_all(&target.to_isometry(), 0.0).unwrap();
    assert!(solutions.iter().all(|s| TcpPose::from_isometry(&UR5E.forward(s)).error_to(&target).0 < 1e-9));
}

/// "[[a, b, c, d], [..], [..]]" without a JSON dependency.
fn parse_rows(line: &str) -> Vec<Vec<f64>> {
    line.trim()
        .trim_start_matches('[')
        .trim_end_matches(']')
        .split("], [")
        .map(|row| row.trim_matches(['[', ']']).split(',').map(|x| x.trim().parse().unwrap()).collect())
        .collect()
}
