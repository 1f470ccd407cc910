//! Sending a program to the simulator's script port.

use std::time::{Duration, Instant};
use ur_link::script::{send_program, ScriptError};
use ur_rtde::modes::RuntimeState;
use ur_sim::{Ports, Simulator};

#[tokio::test]
async fn a_program_reaches_the_controller_and_runs() {
    let sim = Simulator::start(&Ports::ephemeral()).await.unwrap();
    let address = sim.script_addr().to_string();
    let program = "def pr3_probe():\n  textmsg(\"hello\")\n  sleep(1.0)\nend";
    send_program(&address, program, Duration::from_secs(2)).await.unwrap();
    let deadline = Instant::now() + Duration::from_secs(2);
    loop {
        {
            let s = sim.state.lock().unwrap();
            if s.script.as_deref().map(str::trim) == Some(program) {
                assert_eq!(s.runtime_state, RuntimeState::Playing);
                break;
            }
        }
        assert!(Instant::now() < deadline, "program never arrived");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

#[tokio::test]
async fn malformed_programs_are_not_sent() {
    for (program, why) in [("movej([0,0,0,0,0,0])", "start with `def`"), ("def x():\n  sleep(1)\n", "end with `end`")] {
        let err = send_program("127.0.0.1:1", program, Duration::from_secs(1)).await.unwrap_err();
        assert!(matches!(err, ScriptError::Malformed(_)) && err.to_string().contains(why), "{err}");
    }
}
