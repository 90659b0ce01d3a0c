//! # exohal-live
//!
//! A run watched and steered live (docs/design.md §5, §6): every channel
//! the recording has is served over Foxglove's WebSocket protocol
//! (`foxglove.sdk.v1`, Foxglove's own `foxglove` crate) with the same topic,
//! schema name and JSON Schema, so that a layout made for a recording works
//! live; and the operator's controls are its parameters and services.
//!
//! # The control loop never waits for a client
//!
//! The run hands each message to a bounded queue, a tap of the operator
//! ([`exohal_hal::Operator::add_tap`]): one `try_send` of a value, no
//! allocation, no lock; what does not fit is dropped and counted. A
//! publisher thread drains it, encodes each message as the recorder does
//! ([`exohal_hal::record::Encoder`]) and logs it on the channel (the SDK
//! encodes it, takes a mutex and allocates per subscribed client: never on
//! the control thread). Camera frames are queued at `[live] camera_fps`.
//!
//! A client that falls behind loses the oldest messages of its outbox in
//! the server (`[live] client_backlog`), counted per client
//! ([`exohal_hal::run::session::ClientBehind`]); one that stops reading is
//! disconnected once its control messages fill as many, and the server's
//! stop gives it 1 s, so that nothing a client does holds the run up.
//!
//! # The operator's controls
//!
//! Parameters named by their profile keys ([`controls`]): `assist.gains.IS`,
//! `assist.gains.LG`, `assist.gains.DS` (rad) and `run.mode`, which clients
//! set, and `assist.decision`, which they read only. Services
//! ([`requests`]): `/arm`, `/stop`, `/mark`. Each accepted or refused change
//! and each call is an operator note the run records at its next tick
//! (`/safety`, device `operator`, naming the client).
//!
//! # Security
//!
//! The protocol has no authentication. The server binds where it is told
//! (loopback by default); on an address that is not loopback it is
//! read-only (no parameters, no services) unless `[live] remote_control =
//! true`. Client publishing is never offered. A connection is refused
//! before its handshake completes where its `Origin` or `Host` is not
//! allowed ([`admission`]: a page of another site, DNS rebinding), and
//! where `[live] max_clients` connections are open; a client's message is
//! at most `[live] max_message_bytes`, and a handshake must complete in
//! 10 s.

pub mod admission;
pub mod controls;
#[cfg(any(test, feature = "fuzzing"))]
pub mod fuzz;
pub mod requests;

use controls::Controls;
use exohal_core::AssistSettings;
use exohal_core::assist::DecisionRule;
use exohal_hal::record::{
    Channel, Encoder, MessageReceiver, QueueClosed, RecordSink, message_queue,
};
use exohal_hal::run::operator::{OperatorNote, RearmOutcome};
use exohal_hal::run::session::{ClientBehind, LiveSummary};
use exohal_hal::{LiveSection, Operator};
use foxglove::websocket::service::{Request, Service, ServiceSchema};
use foxglove::websocket::{
    AnyClient, Capability, Client, GetParametersResponder, Parameter, ParameterHandler,
    ServerListener, SetParametersResponder,
};
use foxglove::{
    ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServerHandle,
};
use requests::Response;
use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

/// The address `exohal run --live` takes without one.
pub const DEFAULT_ADDRESS: &str = "127.0.0.1:8765";

/// How long `/arm` waits for the run to answer.
const ARM_TIMEOUT: Duration = Duration::from_secs(2);

/// Why the server did not start.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// A channel could not be declared.
    #[error("live: channel {topic}: {source}")]
    Channel {
        /// Its topic.
        topic: &'static str,
        /// The SDK's reason.
        #[source]
        source: foxglove::FoxgloveError,
    },
    /// The server could not listen there.
    #[error("live: cannot serve on {address}: {source}")]
    Bind {
        /// Where.
        address: SocketAddr,
        /// The SDK's reason (the port in use, say).
        #[source]
        source: foxglove::FoxgloveError,
    },
    /// The publisher thread could not start.
    #[error("live: the publisher thread: {0}")]
    Thread(#[source] std::io::Error),
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

type SharedHandle = Arc<Mutex<Option<WebSocketServerHandle>>>;

/// A live server for one run.
pub struct LiveServer {
    /// The SDK's context: the channels and the server are registered in
    /// it, and it must outlive them.
    _context: Arc<Context>,
    handle: SharedHandle,
    publisher: Option<JoinHandle<()>>,
    stop: Arc<AtomicBool>,
    tap: RecordSink,
    clients: Arc<ClientBook>,
    messages: Arc<AtomicU64>,
    address: SocketAddr,
    control: bool,
}

fn note(kind: &'static str, action: String, client: String) -> OperatorNote {
    OperatorNote {
        kind,
        action,
        client: Some(client),
        log: None,
    }
}

/// The clients that connected: their addresses, to name them in the
/// operator's events, and what each one that fell behind missed.
#[derive(Default)]
struct ClientBook {
    connected: AtomicU64,
    addresses: Mutex<BTreeMap<u32, SocketAddr>>,
    behind: Mutex<BTreeMap<u32, ClientBehind>>,
    /// Connections refused before their handshake completed.
    refused: AtomicU64,
    /// The latest refusals, newest last.
    refusals: Mutex<std::collections::VecDeque<String>>,
    /// Per client: the start of its current second of parameter refusals,
    /// how many it recorded in it, and how many it did not.
    refusal_limits: Mutex<BTreeMap<u32, (std::time::Instant, u32, u64)>>,
    /// Parameter refusals past [`REFUSALS_PER_SECOND`], all clients.
    refusals_not_recorded: AtomicU64,
}

/// How many refusals the summary lists.
const REFUSALS_KEPT: usize = 8;

impl ClientBook {
    /// How operator events name a client: `client 3 from 127.0.0.1:51234`.
    fn who(&self, id: impl Into<u32>) -> String {
        let id = id.into();
        match lock(&self.addresses).get(&id) {
            Some(address) => format!("client {id} from {address}"),
            None => format!("client {id}"),
        }
    }

    fn behind(&self, client: &Client, change: impl FnOnce(&mut ClientBehind)) {
        let id = u32::from(client.id());
        let mut behind = lock(&self.behind);
        change(behind.entry(id).or_insert(ClientBehind {
            client: id,
            dropped: 0,
            disconnected: false,
        }));
    }
}

/// Fills the [`ClientBook`] from the SDK's callbacks (patched in,
/// `vendor/foxglove/EXOHAL.md`), on the publisher thread as it logs or on a
/// client's task: quick.
struct Listener(Arc<ClientBook>);

impl ServerListener for Listener {
    fn on_client_connected(&self, client: Client) {
        self.0.connected.fetch_add(1, Ordering::Relaxed);
        lock(&self.0.addresses).insert(client.id().into(), client.addr());
    }

    fn on_messages_dropped(&self, client: Client, count: usize) {
        self.0.behind(&client, |b| b.dropped += count as u64);
    }

    fn on_client_overflowed(&self, client: Client) {
        self.0.behind(&client, |b| b.disconnected = true);
    }

    fn on_connection_refused(&self, addr: SocketAddr, reason: &str) {
        self.0.refused.fetch_add(1, Ordering::Relaxed);
        let mut refusals = lock(&self.0.refusals);
        if refusals.len() == REFUSALS_KEPT {
            refusals.pop_front();
        }
        refusals.push_back(format!("{addr}: {reason}"));
    }
}

/// The parameters: checked by [`Controls`], handed to the operator.
struct ParameterControl {
    controls: Mutex<Controls>,
    operator: Operator,
    clients: Arc<ClientBook>,
    server: SharedHandle,
}

/// The most parameters one `setParameters` request sets; the rest are
/// refused, and the client is told.
pub const MAX_PARAMETERS_PER_REQUEST: usize = 16;

/// The most parameter refusals one client is told of, and records as
/// `parameter-refused` events, a second; the rest are counted, and said
/// (to the client and in the record) once the second is over.
pub const REFUSALS_PER_SECOND: u32 = 10;

impl ParameterControl {
    /// Tells `client` of a refusal and records it as an operator event, at
    /// most [`REFUSALS_PER_SECOND`] a second per client: a client that
    /// floods refusals fills no one's `/safety` with them, and is not
    /// answered with a status message for each. Answering each would fill
    /// its control-plane queue, which disconnects it, so that whether its
    /// later requests are heard would hang on how fast it reads. The
    /// refusals past the limit are counted and said in one message and one
    /// event when the next one comes after its second.
    fn refused(&self, client: &AnyClient, why: String) {
        let id = u32::from(client.id());
        let now = std::time::Instant::now();
        // (start of this second, told in it, not told in it).
        let not_told_before = {
            let mut limits = lock(&self.clients.refusal_limits);
            let (since, told, dropped) = limits.entry(id).or_insert((now, 0, 0));
            let mut before = 0;
            if now.duration_since(*since) >= std::time::Duration::from_secs(1) {
                before = *dropped;
                (*since, *told, *dropped) = (now, 0, 0);
            }
            if *told >= REFUSALS_PER_SECOND {
                *dropped += 1;
                self.clients
                    .refusals_not_recorded
                    .fetch_add(1, Ordering::Relaxed);
                return;
            }
            *told += 1;
            before
        };
        let who = self.clients.who(client.id());
        if not_told_before > 0 {
            let summary = format!(
                "{not_told_before} more refusals in the second before were not told or recorded (more than {REFUSALS_PER_SECOND} a second)"
            );
            client.send_error(summary.clone());
            self.operator
                .note(note("parameter-refused", summary, who.clone()));
        }
        client.send_error(why.clone());
        self.operator.note(note("parameter-refused", why, who));
    }
}

impl ParameterHandler for ParameterControl {
    fn get(
        &self,
        _client: AnyClient,
        names: Vec<String>,
        _request_id: Option<String>,
        responder: GetParametersResponder,
    ) {
        let values = lock(&self.controls).named(&names);
        responder.respond(values);
    }

    fn set(
        &self,
        client: AnyClient,
        parameters: Vec<Parameter>,
        _request_id: Option<String>,
        responder: SetParametersResponder,
    ) {
        let mut controls = lock(&self.controls);
        let mut changed = false;
        if parameters.len() > MAX_PARAMETERS_PER_REQUEST {
            let why = format!(
                "{} parameters in one request: the first {MAX_PARAMETERS_PER_REQUEST} are taken, the other {} ignored",
                parameters.len(),
                parameters.len() - MAX_PARAMETERS_PER_REQUEST
            );
            self.refused(&client, why);
        }
        for p in parameters.iter().take(MAX_PARAMETERS_PER_REQUEST) {
            match controls.set(&p.name, p.value.as_ref()) {
                Ok(settings) => {
                    self.operator.set_assist(settings);
                    let value = serde_json::to_string(&p.value).unwrap_or_default();
                    self.operator.note(note(
                        "parameter-set",
                        format!("{} = {value}, from each leg's next step start", p.name),
                        self.clients.who(client.id()),
                    ));
                    changed = true;
                }
                Err(why) => {
                    self.refused(&client, why.to_string());
                }
            }
        }
        let names: Vec<String> = parameters.iter().map(|p| p.name.clone()).collect();
        let answer = controls.named(&names);
        let all = controls.parameters();
        drop(controls);
        responder.respond(answer);
        if let (true, Some(server)) = (changed, lock(&self.server).as_ref()) {
            server.publish_parameter_values(all);
        }
    }
}

fn service_schema(name: &str, request: &'static str) -> ServiceSchema {
    let json = |name: String, text: &'static str| Schema::new(name, "jsonschema", text.as_bytes());
    ServiceSchema::new(name)
        .with_request("json", json(format!("exohal{name}.Request"), request))
        .with_response(
            "json",
            json(format!("exohal{name}.Response"), requests::schema::RESPONSE),
        )
}

/// A request that does not parse: recorded as the operator's event, and
/// answered as a failed call.
fn refused_request(
    operator: &Operator,
    e: requests::BadRequest,
    client: &str,
) -> requests::BadRequest {
    operator.note(note("bad-request", e.to_string(), client.to_string()));
    e
}

fn services(operator: &Operator, clients: &Arc<ClientBook>) -> Vec<Service> {
    let arm = {
        let (operator, clients) = (operator.clone(), clients.clone());
        Service::builder("/arm", service_schema("/arm", requests::schema::EMPTY))
            .blocking_handler_fn(move |request: Request| {
                let client = clients.who(request.client_id());
                requests::empty("/arm", request.encoding(), request.payload())
                    .map_err(|e| refused_request(&operator, e, &client))?;
                let response = match operator.rearm_and_wait(ARM_TIMEOUT) {
                    RearmOutcome::Armed => Response::accepted("armed: assistance resumes"),
                    RearmOutcome::Refused(faults) => {
                        Response::refused(format!("a fault is present: {faults}"))
                    }
                    RearmOutcome::NoAnswer => {
                        Response::refused("the run did not take it within 2 s (it has not armed a first time yet, or it is ending)")
                    }
                };
                let kind = if response.accepted {
                    "arm"
                } else {
                    "arm-refused"
                };
                operator.note(note(kind, response.reason.clone(), client));
                Ok::<_, requests::BadRequest>(response.to_json())
            })
    };
    let stop = {
        let (operator, clients) = (operator.clone(), clients.clone());
        Service::builder("/stop", service_schema("/stop", requests::schema::EMPTY)).handler_fn(
            move |request: Request| {
                let client = clients.who(request.client_id());
                requests::empty("/stop", request.encoding(), request.payload())
                    .map_err(|e| refused_request(&operator, e, &client))?;
                // Latched as a fault is: the run, its recording and this
                // view go on, and /arm re-arms. Only a run that is ending
                // refuses (it releases the motors anyway).
                let (kind, response) = if operator.stop_requested() {
                    ("stop-refused", Response::refused("the run is ending; the motors are being released"))
                } else {
                    operator.latch();
                    ("stop", Response::accepted("ramping to zero assistance, latched until /arm; the run and its recording go on"))
                };
                operator.note(note(kind, response.reason.clone(), client));
                Ok::<_, requests::BadRequest>(response.to_json())
            },
        )
    };
    let mark = {
        let (operator, clients) = (operator.clone(), clients.clone());
        Service::builder("/mark", service_schema("/mark", requests::schema::MARK)).handler_fn(
            move |request: Request| {
                let client = clients.who(request.client_id());
                let label = requests::mark(request.encoding(), request.payload())
                    .map_err(|e| refused_request(&operator, e, &client))?;
                let queued = operator.note(OperatorNote {
                    kind: "mark",
                    action: label.clone(),
                    client: Some(client),
                    log: Some(format!("mark: {label}")),
                });
                let response = if queued {
                    Response::accepted(format!("marked {label:?} at the next tick"))
                } else {
                    Response::refused("too many requests since the last tick")
                };
                Ok::<_, requests::BadRequest>(response.to_json())
            },
        )
    };
    vec![arm, stop, mark]
}

impl LiveServer {
    /// Starts serving on `address` with `settings` (`[live]`), the run's
    /// first mode and gains `initial`, the decision rule in force (shown as
    /// the read-only `assist.decision`), and the run's `operator`, whose tap
    /// it adds: start it before the run.
    pub fn start(
        settings: &LiveSection,
        address: SocketAddr,
        operator: &Operator,
        initial: AssistSettings,
        decision: DecisionRule,
    ) -> Result<Self, LiveError> {
        let context = Context::new();
        let mut channels: Vec<Arc<RawChannel>> = Vec::with_capacity(Channel::ALL.len());
        for channel in Channel::ALL {
            let raw = ChannelBuilder::new(channel.topic())
                .context(&context)
                .message_encoding("json")
                .schema(Schema::new(
                    channel.schema_name(),
                    "jsonschema",
                    channel.schema(),
                ))
                .build_raw()
                .map_err(|source| LiveError::Channel {
                    topic: channel.topic(),
                    source,
                })?;
            channels.push(raw);
        }
        let control = address.ip().is_loopback() || settings.remote_control;
        let clients = Arc::new(ClientBook::default());
        let handle: SharedHandle = Arc::new(Mutex::new(None));
        let mut capabilities = vec![Capability::Time];
        if control {
            capabilities.extend([Capability::Parameters, Capability::Services]);
        }
        let mut server = context
            .websocket_server()
            .name(format!("exohal {}", env!("CARGO_PKG_VERSION")))
            .bind(address.ip().to_string(), address.port())
            .capabilities(capabilities)
            .supported_encodings(["json"])
            .message_backlog_size(settings.client_backlog)
            .max_clients(settings.max_clients)
            .max_message_size(settings.max_message_bytes)
            .handshake_filter({
                let admission = admission::Admission::new(settings, address);
                Arc::new(move |request: &foxglove::websocket::HandshakeRequest<'_>| {
                    // The SDK's filter answers a message: the refusal's text.
                    admission
                        .check(request.origin, request.host)
                        .map_err(|refusal| refusal.to_string())
                })
            })
            .listener(Arc::new(Listener(clients.clone())));
        if control {
            server = server
                .parameter_handler(Arc::new(ParameterControl {
                    controls: Mutex::new(
                        Controls::new(initial, settings.gain_range_rad).with_decision(decision),
                    ),
                    operator: operator.clone(),
                    clients: clients.clone(),
                    server: handle.clone(),
                }))
                .services(services(operator, &clients));
        }
        let started = server
            .start_blocking()
            .map_err(|source| LiveError::Bind { address, source })?;
        let bound = SocketAddr::new(address.ip(), started.port());
        *lock(&handle) = Some(started);

        let frame_interval_ns = if settings.camera_fps > 0.0 {
            (1e9 / settings.camera_fps) as u64
        } else {
            u64::MAX
        };
        let (tap, receiver) = message_queue(settings.queue_len, frame_interval_ns);
        operator.add_tap(tap.clone());
        let stop = Arc::new(AtomicBool::new(false));
        let messages = Arc::new(AtomicU64::new(0));
        let publisher = {
            let (stop, messages, handle) = (stop.clone(), messages.clone(), handle.clone());
            std::thread::Builder::new()
                .name("exohal-live".into())
                .spawn(move || publish(receiver, channels, &stop, &messages, &handle))
                .map_err(LiveError::Thread)?
        };
        Ok(Self {
            _context: context,
            handle,
            publisher: Some(publisher),
            stop,
            tap,
            clients,
            messages,
            address: bound,
            control,
        })
    }

    /// Where it listens (the port the system gave, for port 0).
    pub fn address(&self) -> SocketAddr {
        self.address
    }

    /// Whether clients may set parameters and call services.
    pub fn control(&self) -> bool {
        self.control
    }

    /// The line to print when it starts: where, and what clients may do.
    pub fn startup_line(&self) -> String {
        let access = if self.control {
            "parameters assist.gains.IS, assist.gains.LG, assist.gains.DS, run.mode (assist.decision shown); services /arm, /stop, /mark".to_string()
        } else {
            format!(
                "read-only: {} is not loopback and [live] remote_control is off (the protocol has no authentication)",
                self.address.ip()
            )
        };
        format!(
            "live: Foxglove WebSocket server on ws://{} (foxglove.sdk.v1); {access}",
            self.address
        )
    }

    /// Clients connected now.
    pub fn client_count(&self) -> usize {
        lock(&self.handle).as_ref().map_or(0, |h| h.client_count())
    }

    /// Stops the publisher (after what is queued) and the server; what it did.
    pub fn finish(mut self) -> LiveSummary {
        self.shut_down();
        let behind: Vec<ClientBehind> = lock(&self.clients.behind).values().cloned().collect();
        let queue_dropped = self.tap.dropped();
        LiveSummary {
            address: format!("ws://{}", self.address),
            clients: self.clients.connected.load(Ordering::Relaxed),
            messages: self.messages.load(Ordering::Relaxed),
            dropped: queue_dropped + behind.iter().map(|b| b.dropped).sum::<u64>(),
            queue_dropped,
            behind,
            control: self.control,
            refused: self.clients.refused.load(Ordering::Relaxed),
            refusals: lock(&self.clients.refusals).iter().cloned().collect(),
            refusals_not_recorded: self.clients.refusals_not_recorded.load(Ordering::Relaxed),
        }
    }
}

impl LiveServer {
    fn shut_down(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(publisher) = self.publisher.take() {
            let _ = publisher.join();
        }
        if let Some(handle) = lock(&self.handle).take() {
            handle.stop().wait_blocking();
        }
    }
}

impl Drop for LiveServer {
    fn drop(&mut self) {
        self.shut_down();
    }
}

/// The publisher thread: drains the tap until told to stop (and the queue
/// is empty), encoding each message as the recorder does and logging it on
/// its channel at its log time; tells clients the run's time at each
/// `/tick`, ten times a second.
fn publish(
    receiver: MessageReceiver,
    channels: Vec<Arc<RawChannel>>,
    stop: &AtomicBool,
    messages: &AtomicU64,
    handle: &SharedHandle,
) {
    let mut encoder = Encoder::default();
    let mut last_time_ns: Option<u64> = None;
    loop {
        let message = match receiver.recv_timeout(Duration::from_millis(50)) {
            Ok(m) => m,
            Err(QueueClosed::Empty) if stop.load(Ordering::Relaxed) => break,
            Err(QueueClosed::Empty) => continue,
            Err(QueueClosed::Closed) => break,
        };
        let _ = encoder.encode(&message, &mut |encoded| {
            let channel = &channels[encoded.channel.index()];
            if channel.has_sinks() {
                channel.log_with_meta(
                    encoded.data,
                    PartialMetadata {
                        log_time: Some(encoded.log_ns),
                    },
                );
                messages.fetch_add(1, Ordering::Relaxed);
            }
            if encoded.channel == Channel::Tick
                && last_time_ns.is_none_or(|t| encoded.log_ns >= t + 100_000_000)
            {
                last_time_ns = Some(encoded.log_ns);
                if let Some(server) = lock(handle).as_ref() {
                    server.broadcast_time(encoded.log_ns);
                }
            }
            Ok(())
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use exohal_core::Mode;
    use exohal_core::assist::AssistGains;

    #[test]
    fn a_non_loopback_server_is_read_only_unless_told_otherwise() {
        let operator = Operator::new();
        let initial = AssistSettings {
            mode: Mode::VisionOn,
            gains: AssistGains::default(),
        };
        let settings = LiveSection::default();
        let local = LiveServer::start(
            &settings,
            "127.0.0.1:0".parse().unwrap(),
            &operator,
            initial,
            DecisionRule::Filter,
        )
        .unwrap();
        assert!(local.control());
        assert!(
            local.startup_line().contains("services /arm, /stop, /mark"),
            "{}",
            local.startup_line()
        );
        assert_ne!(local.address().port(), 0);
        let summary = local.finish();
        assert_eq!(summary.clients, 0);
        assert!(summary.address.starts_with("ws://127.0.0.1:"));
        let open = LiveServer::start(
            &settings,
            "0.0.0.0:0".parse().unwrap(),
            &operator,
            initial,
            DecisionRule::Filter,
        )
        .unwrap();
        assert!(!open.control());
        assert!(
            open.startup_line().contains("read-only"),
            "{}",
            open.startup_line()
        );
        open.finish();
        let trusted = LiveSection {
            remote_control: true,
            ..LiveSection::default()
        };
        let remote = LiveServer::start(
            &trusted,
            "0.0.0.0:0".parse().unwrap(),
            &operator,
            initial,
            DecisionRule::Filter,
        )
        .unwrap();
        assert!(remote.control());
        remote.finish();
    }
}
