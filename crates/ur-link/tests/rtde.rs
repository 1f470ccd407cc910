//! Our RTDE client against the simulator's RTDE server on loopback.

use std::time::{Duration, Instant};
use ur_link::{spawn_receiver, RtdeConfig, RtdeError, RtdeSession};
use ur_rtde::modes::RobotMode;
use ur_rtde::Value;
use ur_sim::{Ports, SharedState, Simulator};

/// The simulator, and its state for the test to change.
async fn sim() -> (Simulator, SharedState) {
    let sim = Simulator::start(&Ports::ephemeral()).await.unwrap();
    let state = std::sync::Arc::clone(&sim.state);
    (sim, state)
}

#[tokio::test]
async fn handshake_then_the_simulated_state_streams_in() {
    let (server, state) = sim().await;
    {
        let mut s = state.lock().unwrap();
        s.robot_mode = RobotMode::Running;
        s.actual_tcp_pose = [0.4, -0.1, 0.3, 0.0, 3.1, 0.0];
    }
    let cfg = RtdeConfig::orchestrator(&server.rtde_addr().to_string(), 500.0);
    let mut session = RtdeSession::connect(&cfg).await.unwrap();
    assert_eq!(session.controller_version.0, 5);
    assert_eq!(session.output().id, 1);
    let first = session.next().await.unwrap();
    assert_eq!(first.get("robot_mode"), Some(&Value::Int32(7)));
    assert_eq!(first.get("actual_TCP_pose"), Some(&Value::Vector6d([0.4, -0.1, 0.3, 0.0, 3.1, 0.0])));
    // The controller clock advances between packages.
    let Some(Value::Double(t0)) = first.get("timestamp").copied() else { panic!("timestamp") };
    let mut t1 = t0;
    for _ in 0..20 {
        if let Some(Value::Double(t)) = session.next().await.unwrap().get("timestamp").copied() {
            t1 = t;
        }
    }
    assert!(t1 > t0, "timestamp {t0} -> {t1}");
}

#[tokio::test]
async fn refused_recipes_name_their_fields() {
    let (server, state) = sim().await;
    let address = server.rtde_addr().to_string();
    let mut cfg = RtdeConfig::orchestrator(&address, 125.0);
    cfg.outputs.push("no_such_field".into());
    let err = RtdeSession::connect(&cfg).await.err().unwrap();
    assert!(matches!(err, RtdeError::Recipe { what: "output", .. }), "{err}");
    assert!(err.to_string().contains("no_such_field (NOT_FOUND"), "{err}");

    // One writer per input: a second session asking for the same register is refused.
    let mut writer = RtdeConfig::orchestrator(&address, 125.0);
    writer.inputs = vec![vec!["input_int_register_24".into(), "input_double_register_24".into()]];
    let mut first = RtdeSession::connect(&writer).await.unwrap();
    first.send_inputs(0, &[Value::Int32(3), Value::Double(0.25)]).await.unwrap();
    let err = RtdeSession::connect(&writer).await.err().unwrap();
    assert!(
        matches!(&err, RtdeError::InUse { fields, .. } if fields == &["input_int_register_24", "input_double_register_24"]),
        "{err}"
    );
    // A register a fieldbus adapter holds, likewise.
    state.lock().unwrap().fieldbus.insert("input_int_register_25".into());
    let mut plc = RtdeConfig::orchestrator(&address, 125.0);
    plc.inputs = vec![vec!["input_int_register_25".into()]];
    let err = RtdeSession::connect(&plc).await.err().unwrap().to_string();
    assert!(err.contains("in use by another client or a fieldbus adapter: input_int_register_25"), "{err}");
    // The first writer's values reached the controller.
    let deadline = Instant::now() + Duration::from_secs(2);
    while state.lock().unwrap().inputs.get("input_int_register_24") != Some(&Value::Int32(3)) {
        assert!(Instant::now() < deadline, "input never applied");
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    // Closing the first session frees its inputs.
    drop(first);
    let deadline = Instant::now() + Duration::from_secs(2);
    loop {
        match RtdeSession::connect(&writer).await {
            Ok(_) => break,
            Err(e) if Instant::now() < deadline => {
                let _ = e;
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
            Err(e) => panic!("inputs never released: {e}"),
        }
    }
}

#[tokio::test]
async fn a_stalled_stream_is_noticed_and_the_link_comes_back() {
    let (server, state) = sim().await;
    let mut cfg = RtdeConfig::orchestrator(&server.rtde_addr().to_string(), 500.0);
    cfg.stale_after = Duration::from_millis(50);
    let (mut rx, task) = spawn_receiver(cfg);
    let wait = |rx: &mut tokio::sync::watch::Receiver<ur_link::LinkState>, f: fn(&ur_link::LinkState) -> bool| {
        let mut rx = rx.clone();
        async move {
            tokio::time::timeout(Duration::from_secs(3), rx.wait_for(f))
                .await
                .expect("state reached in time")
                .unwrap()
                .clone()
        }
    };
    let up = wait(&mut rx, |s| s.connected && s.sample.is_some()).await;
    assert_eq!(up.sessions, 1);

    state.lock().unwrap().stall_stream = true;
    let stalled_at = Instant::now();
    let down = wait(&mut rx, |s| !s.connected).await;
    assert!(down.stale, "{down:?}");
    assert!(stalled_at.elapsed() < Duration::from_millis(500), "noticed after {:?}", stalled_at.elapsed());
    assert!(down.last_error.as_deref().unwrap().contains("stale stream"));

    let last = |s: &ur_link::LinkState| match s.sample.as_ref().and_then(|x| x.get("timestamp")) {
        Some(Value::Double(t)) => *t,
        _ => f64::NAN,
    };
    let stalled_time = last(&down);
    state.lock().unwrap().stall_stream = false;
    // A fresh package, of a new session, arrives.
    let back = tokio::time::timeout(
        Duration::from_secs(3),
        rx.wait_for(|s| s.connected && s.sessions >= 2 && last(s) > stalled_time),
    )
    .await
    .expect("link back in time")
    .unwrap()
    .clone();
    assert!(!back.stale);
    task.abort();
}

#[tokio::test]
async fn nothing_listening_fails_within_the_timeout() {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let address = listener.local_addr().unwrap().to_string();
    drop(listener);
    let started = Instant::now();
    let err = RtdeSession::connect(&RtdeConfig::orchestrator(&address, 125.0)).await.err().unwrap();
    assert!(matches!(err, RtdeError::Io { .. }), "{err}");
    assert!(started.elapsed() < Duration::from_secs(3));
}

#[tokio::test]
async fn a_dropped_connection_is_reestablished() {
    let (server, state) = sim().await;
    let (rx, task) = spawn_receiver(RtdeConfig::orchestrator(&server.rtde_addr().to_string(), 500.0));
    let mut rx2 = rx.clone();
    tokio::time::timeout(Duration::from_secs(3), rx2.wait_for(|s| s.connected && s.sample.is_some()))
        .await
        .expect("connected")
        .unwrap();
    state.lock().unwrap().drop_connections();
    let back = tokio::time::timeout(Duration::from_secs(3), rx2.wait_for(|s| s.connected && s.sessions >= 2))
        .await
        .expect("reconnected in time")
        .unwrap()
        .clone();
    assert!(back.last_error.as_deref().unwrap_or("").contains("closed"), "{back:?}");
    task.abort();
}

#[tokio::test]
async fn a_slow_controller_times_out_within_the_bound() {
    let (server, state) = sim().await;
    state.lock().unwrap().reply_delay = Duration::from_millis(800);
    let mut cfg = RtdeConfig::orchestrator(&server.rtde_addr().to_string(), 125.0);
    cfg.timeout = Duration::from_millis(200);
    let started = Instant::now();
    let err = RtdeSession::connect(&cfg).await.err().unwrap();
    assert!(matches!(err, RtdeError::Timeout { .. }), "{err}");
    assert!(err.to_string().contains("protocol version timed out"), "{err}");
    assert!(started.elapsed() < Duration::from_millis(700), "took {:?}", started.elapsed());
}

/// A controller "may at any time send a text message" (RTDE guide), the handshake
/// included: a fake controller that answers every request with a text message
/// first, as UR's own client tolerates.
#[tokio::test]
async fn text_messages_during_the_handshake_are_skipped() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    use ur_rtde::{decode, encode, Direction, Package, SetupAnswer, WarningLevel};
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let address = listener.local_addr().unwrap().to_string();
    let server = tokio::spawn(async move {
        let (mut stream, _) = listener.accept().await.unwrap();
        let mut buf = Vec::new();
        let mut chunk = [0u8; 4096];
        let mut send = Vec::new();
        loop {
            let n = stream.read(&mut chunk).await.unwrap();
            if n == 0 {
                return;
            }
            buf.extend_from_slice(&chunk[..n]);
            while let Some((package, used)) = decode(Direction::ToController, &buf).unwrap() {
                buf.drain(..used);
                let note = Package::TextMessage {
                    message: "safety checksum changed".into(),
                    source: "controller".into(),
                    level: WarningLevel::Info,
                };
                send.push(note);
                send.push(match package {
                    Package::RequestProtocolVersion { .. } => Package::ProtocolVersionReply { accepted: true },
                    Package::GetControllerVersion => {
                        Package::ControllerVersion { major: 5, minor: 15, bugfix: 0, build: 1 }
                    }
                    Package::SetupOutputs { names, .. } => Package::SetupOutputsReply {
                        recipe_id: 1,
                        answers: names.iter().map(|_| SetupAnswer::Type(ur_rtde::FieldType::Double)).collect(),
                    },
                    Package::Start => Package::StartReply { accepted: true },
                    other => panic!("unexpected {other:?}"),
                });
                for p in send.drain(..) {
                    stream.write_all(&encode(&p).unwrap()).await.unwrap();
                }
            }
        }
    });
    let mut cfg = RtdeConfig::orchestrator(&address, 125.0);
    cfg.outputs = vec!["timestamp".into()];
    let session = RtdeSession::connect(&cfg).await.unwrap();
    assert_eq!(session.controller_version, (5, 15, 0, 1));
    drop(session);
    server.await.unwrap();
}

#[test]
fn the_stale_limit_follows_the_frequency() {
    assert_eq!(ur_link::stale_after_for(500.0), Duration::from_millis(100));
    assert_eq!(ur_link::stale_after_for(10.0), Duration::from_secs(1));
    assert_eq!(ur_link::stale_after_for(50.0), Duration::from_millis(200));
}
