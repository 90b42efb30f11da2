//! Zenoh session set-up, written once for every node and the launcher.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, PoisonError, RwLock, Weak};

use anyhow::Context;
use tokio::sync::mpsc::UnboundedSender;
use zenoh::config::WhatAmI;
use zenoh::matching::{MatchingListener, MatchingStatus};
use zenoh::pubsub::Publisher;
use zenoh::qos::CongestionControl;
use zenoh::sample::{Locality, Sample, SampleKind};
use zenoh::{Config, Session};

use crate::ClockId;

/// Converts a Zenoh error (a boxed error that `?` cannot convert).
pub fn zerr(error: zenoh::Error) -> anyhow::Error {
    anyhow::Error::from_boxed(error)
}

/// Zenoh's runtimes (`ZENOH_RUNTIME`, RON) for a process of vehicles (a
/// vehicle node or a worker): every Zenoh task on one thread. The vehicles
/// step inside the receiving callbacks, so a step is then one thread's work
/// (read the tick, step the vehicles, write their states as one batch)
/// instead of hand-overs between Zenoh's receiving and transmitting threads.
/// On 2 cores this took `workers:2` from about 740 to 2 700 steps/s and 100
/// vehicle processes from about 160 to 300 (docs/performance.md). The
/// launcher keeps Zenoh's defaults: as the router of many links it gains
/// from more threads.
pub const ONE_THREAD_RUNTIME: &str = "(app: (worker_threads: 1), rx: (handover: app), \
     tx: (handover: app), acc: (handover: app), net: (handover: app))";

/// The most vehicles one process may host. With Zenoh on one thread
/// ([`ONE_THREAD_RUNTIME`]) a callback that publishes must find room in the
/// link's queue, since the thread that would empty it is the one waiting:
/// a tick makes every hosted vehicle publish its state (under 128 bytes on
/// the wire), and the deepest data queue Zenoh allows holds 16 batches of
/// 64 KiB ([`BusOptions::hosts_vehicles`]). The larger burst, a Hello's
/// states and `Ready`s, is published from a thread of its own.
pub const MAX_VEHICLES_PER_PROCESS: usize = 16 * 65_535 / 128;

/// Checks a `ZENOH_RUNTIME` the user set. Zenoh parses it when it first
/// needs a runtime and panics on a bad value; parsed here first, a bad value
/// is an error that says so. Without the variable this does nothing (and
/// must not parse: [`ONE_THREAD_RUNTIME`] may still be set later).
pub fn check_zenoh_runtime() -> Result<(), String> {
    let Some(value) = std::env::var_os("ZENOH_RUNTIME") else {
        return Ok(());
    };
    let quiet = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let parsed = std::panic::catch_unwind(|| {
        let _ = &*zenoh_runtime::ZRUNTIME_PARAM;
    });
    std::panic::set_hook(quiet);
    parsed.map_err(|panic| {
        let reason = panic
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| panic.downcast_ref::<&str>().copied())
            .unwrap_or("unreadable");
        format!("ZENOH_RUNTIME = {value:?} is not a Zenoh runtime configuration (RON): {reason}")
    })
}

/// How a node joins the Zenoh network.
#[derive(Debug, Clone, Default)]
pub struct BusOptions {
    /// Peer, client or router; the configuration file's, or else peer.
    pub mode: Option<WhatAmI>,
    /// How long a client keeps trying its `connect` endpoints before it
    /// gives up (Zenoh's default is one try), so that a node may start
    /// before the one it connects to.
    pub connect_patience: Option<std::time::Duration>,
    /// Endpoints to listen on (`tcp/127.0.0.1:7447`); none by default.
    pub listen: Vec<String>,
    /// Endpoints to connect to.
    pub connect: Vec<String>,
    /// A Zenoh JSON5 configuration file: the mode above replaces its mode,
    /// the endpoints above are added to its own.
    pub config_file: Option<PathBuf>,
    /// The session hosts vehicles that publish from Zenoh's callbacks: the
    /// data queue gets Zenoh's maximum depth, see [`MAX_VEHICLES_PER_PROCESS`].
    pub hosts_vehicles: bool,
}

impl BusOptions {
    /// The Zenoh configuration: the file's, or else one with multicast
    /// scouting off and nothing listening unless asked (a default peer would
    /// listen on every interface); the options' mode on top, and their
    /// endpoints added to the file's.
    pub(crate) fn config(&self) -> anyhow::Result<Config> {
        let mut config = match &self.config_file {
            Some(path) => Config::from_file(path)
                .map_err(zerr)
                .with_context(|| format!("reading Zenoh configuration {}", path.display()))?,
            None => Config::default(),
        };
        let mode = self.mode.unwrap_or_else(|| configured_mode(&config));
        // Zenoh's defaults listen on every interface: only what a file
        // itself gives counts.
        let (mut listen, mut connect) = match &self.config_file {
            Some(path) => {
                let given = given_endpoints(path)?;
                (given.listen.of(mode)?, given.connect.of(mode)?)
            }
            None => (Vec::new(), Vec::new()),
        };
        listen.extend(self.listen.iter().cloned());
        connect.extend(self.connect.iter().cloned());
        let list = |endpoints: &[String]| {
            serde_json::to_string(endpoints).expect("a list of strings serialises")
        };
        let mut set = |key: &str, value: String| {
            config
                .insert_json5(key, &value)
                .map_err(zerr)
                .with_context(|| format!("setting Zenoh {key} = {value}"))
        };
        set("mode", format!("\"{mode}\""))?;
        set("listen/endpoints", list(&listen))?;
        set("connect/endpoints", list(&connect))?;
        if let Some(patience) = self.connect_patience {
            set("connect/timeout_ms", patience.as_millis().to_string())?;
            set(
                "connect/retry",
                "{period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2}".into(),
            )?;
        }
        if self.config_file.is_none() {
            set("scouting/multicast/enabled", "false".into())?;
        }
        if self.hosts_vehicles {
            set("transport/link/tx/queue/size/data", "16".into())?;
        }
        Ok(config)
    }

    /// The endpoints the session will listen on: the configuration file's
    /// (for the session's mode) and the options'.
    pub fn listen_endpoints(&self) -> anyhow::Result<Vec<String>> {
        let config = self.config()?;
        configured_endpoints(&config, "listen", configured_mode(&config))
    }

    /// The mode the options or the configuration file name, if either does.
    pub fn named_mode(&self) -> anyhow::Result<Option<WhatAmI>> {
        match (self.mode, &self.config_file) {
            (Some(mode), _) => Ok(Some(mode)),
            (None, Some(_)) => Ok(named_mode(&self.config()?)),
            (None, None) => Ok(None),
        }
    }

    /// Whether the session listens or connects over TLS.
    pub fn uses_tls(&self) -> anyhow::Result<bool> {
        let endpoints = [self.listen_endpoints()?, self.connect_endpoints()?].concat();
        Ok(endpoints
            .iter()
            .any(|endpoint| endpoint.starts_with("tls/")))
    }

    /// Whether the session needs Zenoh on one thread ([`ONE_THREAD_RUNTIME`]
    /// in `ZENOH_RUNTIME`, which the program sets before any thread
    /// starts: Zenoh reads the variable once): it speaks TLS, and the user
    /// set no `ZENOH_RUNTIME`. Zenoh's TLS link reads and writes one TLS
    /// stream from two tasks at once (eclipse-zenoh/zenoh#2557, open in
    /// 1.10.2): on several threads a busy link failed within seconds ("TX
    /// task failed: handshake not complete") and the run lost its nodes; on
    /// one thread the two tasks take turns.
    pub fn needs_one_thread(&self) -> anyhow::Result<bool> {
        Ok(self.uses_tls()? && std::env::var_os("ZENOH_RUNTIME").is_none())
    }

    /// The endpoints the session will connect to: the file's and the options'.
    pub fn connect_endpoints(&self) -> anyhow::Result<Vec<String>> {
        let config = self.config()?;
        configured_endpoints(&config, "connect", configured_mode(&config))
    }

    /// Opens a session.
    pub async fn open(&self) -> anyhow::Result<Session> {
        let config = self.config()?;
        zenoh::open(config)
            .await
            .map_err(zerr)
            .context("opening the Zenoh session")
    }
}

/// The mode a configuration names (peer when it names none).
fn configured_mode(config: &Config) -> WhatAmI {
    named_mode(config).unwrap_or(WhatAmI::Peer)
}

/// The mode a configuration names, if it names one.
fn named_mode(config: &Config) -> Option<WhatAmI> {
    let json = config.get_json("mode").ok()?;
    let mode = serde_json::from_str::<Option<String>>(&json)
        .ok()
        .flatten()?;
    mode.parse().ok()
}

/// A session's `listen` or `connect` endpoints for `mode` (after
/// [`BusOptions::config`] set them).
fn configured_endpoints(config: &Config, what: &str, mode: WhatAmI) -> anyhow::Result<Vec<String>> {
    let json = config
        .get_json(&format!("{what}/endpoints"))
        .map_err(zerr)?;
    let value: serde_json::Value = serde_json::from_str(&json)
        .with_context(|| format!("reading Zenoh {what}/endpoints = {json}"))?;
    Endpoints(value).of(mode)
}

/// The endpoints a configuration file itself gives (not Zenoh's defaults,
/// which listen on every interface).
struct Given {
    listen: Endpoints,
    connect: Endpoints,
}

/// A `listen` or `connect` endpoints value: one list, or one per mode
/// (`{router: [...], peer: [...]}`), or nothing.
struct Endpoints(serde_json::Value);

impl Endpoints {
    fn of(&self, mode: WhatAmI) -> anyhow::Result<Vec<String>> {
        let endpoints = match &self.0 {
            serde_json::Value::Object(modes) => {
                modes.get(mode.to_str()).cloned().unwrap_or_default()
            }
            list => list.clone(),
        };
        let endpoints: Option<Vec<String>> = serde_json::from_value(endpoints)
            .with_context(|| format!("reading Zenoh endpoints {}", self.0))?;
        Ok(endpoints.unwrap_or_default())
    }
}

/// What `path` sets under `listen/endpoints` and `connect/endpoints`.
fn given_endpoints(path: &std::path::Path) -> anyhow::Result<Given> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading Zenoh configuration {}", path.display()))?;
    let file: serde_json::Value = json5::from_str(&text)
        .with_context(|| format!("reading Zenoh configuration {}", path.display()))?;
    let endpoints = |what: &str| Endpoints(file[what]["endpoints"].clone());
    Ok(Given {
        listen: endpoints("listen"),
        connect: endpoints("connect"),
    })
}

/// A free TCP port on the loopback interface, for a router the launcher's
/// children (or a test's sessions) connect to.
pub fn free_loopback_port() -> anyhow::Result<u16> {
    let listener =
        std::net::TcpListener::bind("127.0.0.1:0").context("finding a free loopback port")?;
    Ok(listener.local_addr()?.port())
}

/// Declares a publisher for the lockstep: never drops (blocking congestion
/// control; delivery is reliable by default).
pub async fn lockstep_publisher(
    session: &Session,
    key: String,
) -> anyhow::Result<zenoh::pubsub::Publisher<'static>> {
    lockstep_publisher_to(session, key, Locality::Any).await
}

/// [`lockstep_publisher`] to `destination` only.
pub(crate) async fn lockstep_publisher_to(
    session: &Session,
    key: String,
    destination: Locality,
) -> anyhow::Result<zenoh::pubsub::Publisher<'static>> {
    session
        .declare_publisher(key)
        .congestion_control(CongestionControl::Block)
        .allowed_destination(destination)
        .await
        .map_err(zerr)
}

/// What a subscription's callback is given: a sample's key, payload and
/// clock identity.
type Handler = dyn Fn(&str, &[u8], Option<ClockId>) + Send + Sync;

/// The states that hosts on a session publish, handed straight to the
/// subscribers to them registered here (the clock and the recorder of
/// `launch` and `replay`, which share the hosts' session in `tasks`; a
/// subscriber not registered hears nothing from these hosts, and one that
/// is must subscribe to state keys). Zenoh's own delivery
/// inside a session builds a `Sample` and runs its dispatch for each
/// subscriber: at every step, N times each on the lockstep's thread. A host
/// given these publishes its states to other sessions only, and calls the
/// subscribers here, with the key and bytes it publishes, on the thread
/// where Zenoh would have called them. States from other sessions still
/// come through Zenoh.
///
/// A run whose every vehicle is on such a host, with no external vehicle
/// and no observer waited for ([`LocalStates::new`]), has no node in other
/// sessions that must hear its states. Its host then puts them on Zenoh
/// only while another session subscribes to them ([`StatesWatched`]): the
/// routing of N puts a step, to nobody, was most of the lockstep's time in
/// `tasks` at 10 000 vehicles. A tool that subscribes during the run hears
/// the states from a moment after its subscription reaches the session
/// (Zenoh tells the matching listener from a task of its own).
#[derive(Clone, Default)]
pub struct LocalStates {
    handlers: Arc<RwLock<Vec<Weak<Handler>>>>,
    on_demand: bool,
}

impl LocalStates {
    /// States for this session's subscribers; with `on_demand`, to other
    /// sessions only while they subscribe, for a host of the whole run.
    pub fn new(on_demand: bool) -> LocalStates {
        LocalStates {
            on_demand,
            ..LocalStates::default()
        }
    }

    /// Whether a host of the whole run puts its states on Zenoh only while
    /// another session subscribes to them.
    pub(crate) fn on_demand(&self) -> bool {
        self.on_demand
    }

    /// Hands a state (`key`, `payload`) to every subscriber still there.
    pub(crate) fn deliver(&self, key: &str, payload: &[u8]) {
        let handlers = self.handlers.read().unwrap_or_else(PoisonError::into_inner);
        for handler in handlers.iter().filter_map(Weak::upgrade) {
            handler(key, payload, None);
        }
    }

    /// Adds a subscriber, for as long as its subscription holds `handler`.
    fn listen(&self, handler: &Arc<Handler>) {
        let mut handlers = self
            .handlers
            .write()
            .unwrap_or_else(PoisonError::into_inner);
        handlers.retain(|handler| handler.strong_count() > 0);
        handlers.push(Arc::downgrade(handler));
    }
}

/// Whether any other session subscribes to a state of a run: a publisher on
/// all its state keys (`platoon/<run>/vehicle/*/state`), to other sessions
/// only, that never publishes, and its matching listener, which Zenoh tells
/// of each change once the subscription or its end reaches this session.
pub(crate) struct StatesWatched {
    watched: Arc<AtomicBool>,
    _listener: MatchingListener<()>,
    _publisher: Publisher<'static>,
}

impl StatesWatched {
    /// Watches the subscribers to `run`'s states on other sessions.
    pub(crate) async fn new(session: &Session, run: &str) -> anyhow::Result<StatesWatched> {
        let key = platoon_messages::topics::all_vehicle_states(run);
        let publisher = lockstep_publisher_to(session, key, Locality::Remote).await?;
        let watched = Arc::new(AtomicBool::new(false));
        // Declaring the listener tells it the status at once if it matches.
        let listener = {
            let watched = watched.clone();
            publisher
                .matching_listener()
                .callback(move |status: MatchingStatus| {
                    watched.store(status.matching(), Ordering::Release)
                })
                .await
                .map_err(zerr)?
        };
        Ok(StatesWatched {
            watched,
            _listener: listener,
            _publisher: publisher,
        })
    }

    /// Whether another session subscribes now.
    pub(crate) fn now(&self) -> bool {
        self.watched.load(Ordering::Acquire)
    }
}

/// Runs a node's callback and keeps a panic (a bug) inside it: unwinding
/// into Zenoh would kill its receiving task, or, inside one session, the
/// publisher (in `tasks`, the clock, which then could not close the run).
/// The node whose callback panicked stops answering, and the clock's step
/// timeout names it.
fn contain(key: &str, callback: impl FnOnce()) {
    if std::panic::catch_unwind(std::panic::AssertUnwindSafe(callback)).is_err() {
        tracing::error!("a node's callback panicked on {key}; the node stops answering");
    }
}

/// Subscribes to `key`, calling `handle` with each sample's key, payload
/// and the clock identity its attachment carries. The callback runs on Zenoh's receiving thread, or, inside one session, on
/// the publisher's thread: it must not wait for anything but a publication
/// (or, in the recorder, room in its writer's queue).
pub async fn on_sample(
    session: &Session,
    key: String,
    handle: impl Fn(&str, &[u8], Option<ClockId>) + Send + Sync + 'static,
) -> anyhow::Result<zenoh::pubsub::Subscriber<()>> {
    on_sample_and_local(session, key, None, handle).await
}

/// [`on_sample`], and with `local` also the states that hosts on this
/// session publish ([`LocalStates`]), while the subscription lasts.
pub async fn on_sample_and_local(
    session: &Session,
    key: String,
    local: Option<&LocalStates>,
    handle: impl Fn(&str, &[u8], Option<ClockId>) + Send + Sync + 'static,
) -> anyhow::Result<zenoh::pubsub::Subscriber<()>> {
    let handle: Arc<Handler> = Arc::new(move |key: &str, payload: &[u8], from| {
        contain(key, || handle(key, payload, from))
    });
    if let Some(local) = local {
        local.listen(&handle);
    }
    session
        .declare_subscriber(key)
        .callback(move |sample: Sample| {
            let payload = sample.payload().to_bytes();
            let attachment = sample.attachment().map(|bytes| bytes.to_bytes());
            let from = crate::clock_id(attachment.as_deref());
            handle(sample.key_expr().as_str(), &payload, from);
        })
        .await
        .map_err(zerr)
}

/// Subscribes to `key`, forwarding each sample (key, payload, clock) into
/// `events` through `map`, for nodes that do their work in a task.
/// With `local`, the states hosts on this session publish too
/// ([`LocalStates`]).
pub async fn forward<E: Send + 'static>(
    session: &Session,
    key: String,
    local: Option<&LocalStates>,
    events: UnboundedSender<E>,
    map: impl Fn(&str, &[u8], Option<ClockId>) -> Option<E> + Send + Sync + 'static,
) -> anyhow::Result<zenoh::pubsub::Subscriber<()>> {
    on_sample_and_local(session, key, local, move |key, payload, from| {
        if let Some(event) = map(key, payload, from) {
            // A closed channel means the node is done: nothing to deliver.
            let _ = events.send(event);
        }
    })
    .await
}

/// Subscribes to `key`, forwarding each payload decoded as a `T` through
/// `event` (which hears the clock identity too, and may drop it), or, when
/// it does not decode, `malformed(key, why)`.
pub async fn forward_decoded<T, E>(
    session: &Session,
    key: String,
    local: Option<&LocalStates>,
    events: UnboundedSender<E>,
    event: impl Fn(T, Option<ClockId>) -> Option<E> + Send + Sync + 'static,
    malformed: fn(&str, String) -> E,
) -> anyhow::Result<zenoh::pubsub::Subscriber<()>>
where
    T: serde::de::DeserializeOwned,
    E: Send + 'static,
{
    forward(session, key, local, events, move |key, payload, from| {
        match platoon_messages::codec::decode::<T>(payload) {
            Ok(message) => event(message, from),
            Err(e) => Some(malformed(key, e.to_string())),
        }
    })
    .await
}

/// Watches liveliness tokens under `key` and calls `departed` with the key
/// of each token that disappears (a node that left or died). With history:
/// a session that was never told of a token already there is not told
/// either when the link to its node breaks (a launcher killed with SIGKILL
/// was never seen to leave), only when the node undeclares it.
pub(crate) async fn on_departure(
    session: &Session,
    key: String,
    departed: impl Fn(&str) + Send + Sync + 'static,
) -> anyhow::Result<zenoh::pubsub::Subscriber<()>> {
    on_presence(session, key, true, move |key, alive| {
        if !alive {
            departed(key)
        }
    })
    .await
}

/// Watches liveliness tokens under `key`: `changed(key, alive)` hears each
/// token that appears (with `history`, also those already there) and each
/// that disappears.
pub(crate) async fn on_presence(
    session: &Session,
    key: String,
    history: bool,
    changed: impl Fn(&str, bool) + Send + Sync + 'static,
) -> anyhow::Result<zenoh::pubsub::Subscriber<()>> {
    session
        .liveliness()
        .declare_subscriber(key)
        .history(history)
        .callback(move |sample: Sample| {
            let key = sample.key_expr().as_str();
            let alive = sample.kind() == SampleKind::Put;
            contain(key, || changed(key, alive));
        })
        .await
        .map_err(zerr)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Polls `watched` for up to 10 s until it says `expected`.
    async fn until(watched: &StatesWatched, expected: bool) -> bool {
        for _ in 0..1000 {
            if watched.now() == expected {
                return true;
            }
            tokio::time::sleep(std::time::Duration::from_millis(10)).await;
        }
        false
    }

    #[test]
    fn the_states_are_watched_while_another_session_subscribes_to_one() {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .enable_all()
            .build()
            .unwrap();
        runtime.block_on(async {
            let endpoint = format!("tcp/127.0.0.1:{}", free_loopback_port().unwrap());
            let launcher = BusOptions {
                mode: Some(WhatAmI::Router),
                listen: vec![endpoint.clone()],
                ..BusOptions::default()
            };
            let launcher = launcher.open().await.unwrap();
            let watched = StatesWatched::new(&launcher, "w").await.unwrap();
            assert!(!watched.now());
            // The session's own subscribers hear the states directly, so
            // they do not count; nor does another run's or topic's reader.
            let tool = BusOptions {
                mode: Some(WhatAmI::Client),
                connect: vec![endpoint],
                ..BusOptions::default()
            };
            let tool = tool.open().await.unwrap();
            let _own = launcher
                .declare_subscriber("platoon/w/vehicle/*/state")
                .await
                .unwrap();
            let _other_run = tool
                .declare_subscriber("platoon/x/vehicle/3/state")
                .await
                .unwrap();
            let _clock = tool.declare_subscriber("platoon/w/clock").await.unwrap();
            tokio::time::sleep(std::time::Duration::from_millis(300)).await;
            assert!(!watched.now());
            let reader = tool
                .declare_subscriber("platoon/w/vehicle/3/state")
                .await
                .unwrap();
            assert!(until(&watched, true).await, "a reader of vehicle 3");
            drop(reader);
            assert!(until(&watched, false).await, "the reader gone");
            let everything = tool.declare_subscriber("platoon/**").await.unwrap();
            assert!(until(&watched, true).await, "a reader of everything");
            drop(everything);
            tool.close().await.unwrap();
            launcher.close().await.unwrap();
        });
    }

    fn file(text: &str) -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("zenoh.json5");
        std::fs::write(&path, text).unwrap();
        (dir, path)
    }

    #[test]
    fn a_files_endpoints_are_kept_and_the_options_add_to_them_but_zenohs_defaults_are_not() {
        // Only authentication: Zenoh's default would listen on every
        // interface (tcp/[::]:0 for a peer, tcp/[::]:7447 for a router).
        let (_dir, path) =
            file("{ transport: { auth: { usrpwd: { user: \"u\", password: \"p\" } } } }");
        let bus = |mode: WhatAmI, listen: &[&str]| BusOptions {
            mode: Some(mode),
            listen: listen.iter().map(|e| e.to_string()).collect(),
            config_file: Some(path.clone()),
            ..BusOptions::default()
        };
        assert!(bus(WhatAmI::Peer, &[])
            .listen_endpoints()
            .unwrap()
            .is_empty());
        assert!(bus(WhatAmI::Router, &[])
            .listen_endpoints()
            .unwrap()
            .is_empty());
        let local = "tcp/127.0.0.1:9";
        assert_eq!(
            bus(WhatAmI::Router, &[local]).listen_endpoints().unwrap(),
            [local]
        );
        // A list for every mode, or one per mode; the options' come after.
        let (_dir, path) = file(
            "{ listen: { endpoints: { router: [\"tls/0.0.0.0:7447\"], peer: [] } }, \
               connect: { endpoints: [\"tcp/10.0.0.1:7447\"] } }",
        );
        let router = BusOptions {
            mode: Some(WhatAmI::Router),
            listen: vec![local.into()],
            config_file: Some(path.clone()),
            ..BusOptions::default()
        };
        assert_eq!(
            router.listen_endpoints().unwrap(),
            ["tls/0.0.0.0:7447", local]
        );
        assert_eq!(router.connect_endpoints().unwrap(), ["tcp/10.0.0.1:7447"]);
        assert!(router.uses_tls().unwrap());
        let peer = BusOptions {
            mode: Some(WhatAmI::Peer),
            ..router
        };
        assert_eq!(peer.listen_endpoints().unwrap(), [local]);
        assert!(!peer.uses_tls().unwrap());
    }
}
