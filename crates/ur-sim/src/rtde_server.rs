//! The RTDE server: handshake, recipes with per-connection input ownership, data
//! streaming at the requested frequency (`ur-interfaces.md` §2, `rtde-interop.md`).

use crate::fields::{input_type, output_type};
use crate::server::TcpServer;
use crate::state::SharedState;
use std::sync::Arc;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio::sync::watch;
use ur_rtde::{decode, encode, Direction, Package, Recipe, SetupAnswer, Value, WarningLevel, PROTOCOL_VERSION};

/// The controller version the simulator reports (an e-Series on 5.15).
pub const CONTROLLER_VERSION: (u32, u32, u32, u32) = (5, 15, 0, 12345);

/// How long a closed connection's inputs stay IN_USE.
pub const IN_USE_RELEASE: std::time::Duration = std::time::Duration::from_millis(100);

/// Starts the RTDE server on `bind`; data packages follow the control cycles of
/// `cycles` (see [`crate::clock`]).
pub async fn start(bind: &str, state: SharedState, cycles: watch::Receiver<u64>) -> std::io::Result<TcpServer> {
    TcpServer::start(bind, move |stream, id| serve(stream, id, Arc::clone(&state), cycles.clone())).await
}

/// One client connection.
struct Session {
    id: u64,
    state: SharedState,
    output: Option<Recipe>,
    frequency: f64,
    inputs: Vec<Recipe>,
    streaming: bool,
}

async fn serve(mut stream: TcpStream, id: u64, state: SharedState, mut cycles: watch::Receiver<u64>) {
    let _ = stream.set_nodelay(true);
    let mut session = Session { id, state, output: None, frequency: 500.0, inputs: Vec::new(), streaming: false };
    let mut buf = Vec::with_capacity(4096);
    let mut chunk = [0u8; 4096];
    // Every floor(500 / f)-th control cycle carries a package.
    let mut decimation = 1u64;
    let generation = session.state.lock().expect("state lock").drop_generation;
    loop {
        if session.state.lock().expect("state lock").drop_generation != generation {
            // Fault injection: the connection is cut.
            break;
        }
        tokio::select! {
            read = stream.read(&mut chunk) => {
                let Ok(n) = read else { break };
                if n == 0 {
                    break;
                }
                buf.extend_from_slice(&chunk[..n]);
                loop {
                    match decode(Direction::ToController, &buf) {
                        Ok(Some((package, used))) => {
                            buf.drain(..used);
                            let replies = session.handle(package);
                            if let Some(f) = replies.1 {
                                decimation = ((500.0 / f).floor() as u64).max(1);
                            }
                            let delay = session.state.lock().expect("state lock").reply_delay;
                            if !replies.0.is_empty() && !delay.is_zero() {
                                tokio::time::sleep(delay).await;
                            }
                            for reply in replies.0 {
                                if write(&mut stream, &reply).await.is_err() {
                                    session.release();
                                    return;
                                }
                            }
                        }
                        Ok(None) => break,
                        Err(e) => {
                            // What a real controller does with garbage: say so, hang up.
                            let message = Package::TextMessage {
                                message: format!("protocol error: {e}").chars().take(255).collect(),
                                source: "ur-sim".into(),
                                level: WarningLevel::Exception,
                            };
                            let _ = write(&mut stream, &message).await;
                            session.release();
                            return;
                        }
                    }
                }
            }
            changed = cycles.changed(), if session.streaming => {
                if changed.is_err() {
                    break;
                }
                let cycle = *cycles.borrow_and_update();
                if cycle.is_multiple_of(decimation) {
                    if let Some(data) = session.data() {
                        if write(&mut stream, &data).await.is_err() {
                            break;
                        }
                        session.state.lock().expect("state lock").packages_sent += 1;
                    }
                }
            }
        }
    }
    session.release();
}

async fn write(stream: &mut TcpStream, package: &Package) -> std::io::Result<()> {
    let bytes = encode(package).map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e))?;
    stream.write_all(&bytes).await
}

impl Session {
    /// Replies to one package, and a new streaming frequency if it set one.
    fn handle(&mut self, package: Package) -> (Vec<Package>, Option<f64>) {
        match package {
            Package::RequestProtocolVersion { version } => {
                (vec![Package::ProtocolVersionReply { accepted: version == PROTOCOL_VERSION }], None)
            }
            Package::GetControllerVersion => {
                let (major, minor, bugfix, build) = crate::rtde_server::CONTROLLER_VERSION;
                (vec![Package::ControllerVersion { major, minor, bugfix, build }], None)
            }
            Package::SetupOutputs { frequency, names } => {
                let answers: Vec<SetupAnswer> =
                    names.iter().map(|n| output_type(n).map_or(SetupAnswer::NotFound, SetupAnswer::Type)).collect();
                // e-Series: 1..500 Hz; a valid recipe gets id 1 (one output recipe).
                let valid = (1.0..=500.0).contains(&frequency);
                let recipe = Recipe::from_setup(&names, 1, &answers).ok().filter(|_| valid);
                let recipe_id = if recipe.is_some() { 1 } else { 0 };
                self.output = recipe;
                self.frequency = frequency.clamp(1.0, 500.0);
                (vec![Package::SetupOutputsReply { recipe_id, answers }], Some(self.frequency))
            }
            Package::SetupInputs { names } => {
                let mut state = self.state.lock().expect("state lock");
                let answers: Vec<SetupAnswer> = names
                    .iter()
                    .map(|n| match input_type(n) {
                        None => SetupAnswer::NotFound,
                        Some(_) if state.fieldbus.contains(n) => SetupAnswer::InUse,
                        Some(_) if state.owners.get(n).is_some_and(|o| *o != self.id) => SetupAnswer::InUse,
                        Some(t) => SetupAnswer::Type(t),
                    })
                    .collect();
                // Ids 1, 2, 3 … per connection, as clients assume; 0 = refused.
                let next = u8::try_from(self.inputs.len() + 1).unwrap_or(0);
                match Recipe::from_setup(&names, next, &answers) {
                    Ok(recipe) if next != 0 => {
                        for name in &names {
                            state.owners.insert(name.clone(), self.id);
                        }
                        self.inputs.push(recipe);
                        (vec![Package::SetupInputsReply { recipe_id: next, answers }], None)
                    }
                    _ => (vec![Package::SetupInputsReply { recipe_id: 0, answers }], None),
                }
            }
            Package::Start => {
                self.streaming = self.output.is_some();
                (vec![Package::StartReply { accepted: self.streaming }], None)
            }
            Package::Pause => {
                self.streaming = false;
                (vec![Package::PauseReply { accepted: true }], None)
            }
            Package::Data { recipe_id, payload } => {
                let recipe = self.inputs.iter().find(|r| r.id == recipe_id);
                if let Some(values) = recipe.and_then(|r| r.decode(recipe_id, &payload).ok()) {
                    let mut state = self.state.lock().expect("state lock");
                    for ((name, _), value) in recipe.expect("found").fields.iter().zip(values) {
                        state.inputs.insert(name.clone(), value);
                    }
                    // The speed slider, where the recipe's mask says to set it.
                    if let (Some(Value::Uint32(mask)), Some(Value::Double(f))) =
                        (state.inputs.get("speed_slider_mask"), state.inputs.get("speed_slider_fraction"))
                    {
                        if mask & 1 == 1 && f.is_finite() {
                            state.speed_slider = f.clamp(0.0, 1.0);
                        }
                    }
                }
                (vec![], None)
            }
            // Text messages from clients land in the log; replies never come from clients.
            _ => (vec![], None),
        }
    }

    /// The data package of the output recipe, unless the stream is stalled.
    fn data(&self) -> Option<Package> {
        let recipe = self.output.as_ref()?;
        let state = self.state.lock().expect("state lock");
        if state.stall_stream {
            return None;
        }
        let values: Vec<_> = recipe.fields.iter().map(|(n, t)| state.output(n, *t)).collect();
        recipe.encode(&values).ok()
    }

    /// Gives up this connection's inputs, a moment after it closed, as a controller
    /// does (a client that reconnects at once is told IN_USE and must retry).
    fn release(&self) {
        let (state, id) = (Arc::clone(&self.state), self.id);
        tokio::spawn(async move {
            tokio::time::sleep(IN_USE_RELEASE).await;
            state.lock().expect("state lock").owners.retain(|_, owner| *owner != id);
        });
    }
}
