//! The zenoh half: the connection flags ([`ZenohArgs`]) and the
//! configuration they make, sessions, the tokio runtime, queries, decoding
//! and publishers. Only with the `net` feature: the pure crates' users
//! (the Python binding) build without zenoh and tokio.

use crate::{one_line, FlagError};
use protocol::codec::{self, DecodeError, MAX_MESSAGE_BYTES};
use protocol::wire::Message;
use zenoh::qos::CongestionControl;
use zenoh::sample::Sample;
use zenoh::{Session, Wait};

/// The agent's default `ZENOH_RUNTIME`: every zenoh runtime handed over to
/// one thread, the receiving one.
///
/// An agent answers an announcement (and reports an allocation) from inside
/// the subscriber's callback, on that thread; the transmit task that writes
/// the answer then runs on the same thread as soon as the callback returns,
/// with no wake-up of another thread. That is most of a round's cost on a
/// loaded machine: netbench's fan-out round trip with 10 echo processes
/// drops from about 470 µs to about 370 µs (BENCHMARKS.md).
///
/// The catch: a put that finds the transmit queue full waits for the
/// transmit task, which only the waiting thread could run. The agent's
/// publishers are therefore not `express` (see [`batched_publisher`]): a
/// put appends to the current 64 KiB batch instead of taking a batch of its
/// own, so a backlog of hundreds of messages (an agent thawed after a
/// freeze) fits in one batch. A put could only wait if more than the two
/// batches of zenoh's default queue (128 KiB, over a thousand messages)
/// piled up before the transmit task ran again; an agent writes at most two
/// small messages per message it receives. The test
/// `a_frozen_agent_is_resigned_at_the_round_deadline` deadlocked with
/// express publishers and passes with batched ones.
pub const AGENT_ZENOH_RUNTIME: &str = "(app: (handover: rx), acc: (handover: rx), tx: (handover: rx), net: (handover: rx), rx: (worker_threads: 1))";

/// A zenoh session's role.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    Client,
    Peer,
    Router,
}

impl Mode {
    fn name(self) -> &'static str {
        match self {
            Mode::Client => "client",
            Mode::Peer => "peer",
            Mode::Router => "router",
        }
    }
}

/// How a process reaches the others. Multicast scouting is always off: a
/// process talks to the endpoints it is given and to nothing else.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct ZenohArgs {
    /// A zenoh configuration file (json5, zenoh's own keys: credentials,
    /// TLS, access control, ...), as `scenario deploy` writes one per
    /// process. The flags below are applied over it.
    #[arg(long = "zenoh-config", value_name = "FILE")]
    pub zenoh_config: Option<std::path::PathBuf>,
    /// An endpoint to connect to, such as tcp/127.0.0.1:7447 (repeatable).
    #[arg(long = "connect", value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// An endpoint to listen on, such as tcp/127.0.0.1:7447 (repeatable).
    #[arg(long = "listen", value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// The session's mode (default: the service's own).
    #[arg(long, value_enum)]
    pub mode: Option<Mode>,
    /// How long to keep trying the --connect endpoints at start, in
    /// milliseconds.
    #[arg(long, value_name = "MS", default_value_t = 30_000)]
    pub connect_timeout_ms: u64,
    /// Run without --zenoh-config, so with no credentials: no router that
    /// enforces a deployment's access control lets this process in, and a
    /// router started so enforces nothing. For benchmarks and tests of the
    /// plain configuration only.
    #[arg(long, conflicts_with = "zenoh_config")]
    pub insecure: bool,
}

impl ZenohArgs {
    /// Client-mode args connecting to `endpoint`.
    pub fn client(endpoint: &str) -> ZenohArgs {
        ZenohArgs {
            zenoh_config: None,
            connect: vec![endpoint.to_string()],
            listen: Vec::new(),
            mode: Some(Mode::Client),
            connect_timeout_ms: 30_000,
            insecure: false,
        }
    }

    /// The run's processes take their credentials from `--zenoh-config`:
    /// without it they refuse to start unless `--insecure` says so.
    pub fn require_credentials(&self, what: &str) -> Result<(), FlagError> {
        if self.zenoh_config.is_none() && !self.insecure {
            return Err(FlagError::of(
                "--zenoh-config".to_string(),
                format!(
                    "the {what} needs its credentials: give the FILE `scenario deploy` wrote for it ({}), or --insecure to run with none",
                    if what == "agent" {
                        "DIR/zenoh/patient-<p>.json5"
                    } else {
                        "DIR/zenoh/auctioneer.json5, or DIR/router.json5 when it is the router"
                    }
                ),
            ));
        }
        Ok(())
    }

    /// The same args with the zenoh configuration file `file`.
    pub fn with_config(mut self, file: impl Into<std::path::PathBuf>) -> ZenohArgs {
        self.zenoh_config = Some(file.into());
        self
    }

    /// The zenoh configuration, with `default_mode` unless `--mode` says
    /// otherwise. A client must be given an endpoint.
    pub fn config(&self, default_mode: Mode) -> Result<zenoh::Config, FlagError> {
        let mode = self.mode.unwrap_or(default_mode);
        let mut config = match &self.zenoh_config {
            None => zenoh::Config::default(),
            Some(file) => zenoh::Config::from_file(file).map_err(|e| {
                FlagError::of(
                    "--zenoh-config".to_string(),
                    format!("{}: {}", file.display(), one_line(&e.to_string())),
                )
            })?,
        };
        let mut set = |flag: &str, key: &str, value: String| {
            config
                .insert_json5(key, &value)
                .map_err(|e| FlagError::of(flag.to_string(), format!("invalid value {value}: {e}")))
        };
        set("--mode", "mode", format!("\"{}\"", mode.name()))?;
        for endpoint in &self.connect {
            check_endpoint("--connect", endpoint)?;
        }
        for endpoint in &self.listen {
            check_endpoint("--listen", endpoint)?;
        }
        if !self.connect.is_empty() || self.zenoh_config.is_none() {
            set("--connect", "connect/endpoints", json_list(&self.connect))?;
        }
        if !self.listen.is_empty() || self.zenoh_config.is_none() {
            set("--listen", "listen/endpoints", json_list(&self.listen))?;
        }
        let timeout = i64::try_from(self.connect_timeout_ms).unwrap_or(i64::MAX);
        set(
            "--connect-timeout-ms",
            "connect/timeout_ms",
            timeout.to_string(),
        )?;
        set(
            "--connect",
            "scouting/multicast/enabled",
            "false".to_string(),
        )?;
        // Every real message is a few hundred bytes: refuse to reassemble
        // anything much larger than the codec would accept.
        set(
            "--connect",
            "transport/link/rx/max_message_size",
            (2 * MAX_MESSAGE_BYTES).to_string(),
        )?;
        // A run of a thousand agents is a thousand and one sessions on the
        // router (the collector too): zenoh's default cap is 1000.
        set(
            "--connect",
            "transport/unicast/max_sessions",
            "100000".to_string(),
        )?;
        // A client whose router went tries again every 250 ms at first and
        // every second at most (zenoh's default: 1 s, doubling up to 4 s),
        // so that it is back within a second of its router, well inside a
        // round deadline: a router restart is then a blip (docs/network.md
        // "Failures"). A configuration file's own `connect/retry` stays.
        let retry_unset = config
            .get_json("connect/retry")
            .map(|j| j.trim() == "null")
            .unwrap_or(true);
        if retry_unset {
            config
                .insert_json5(
                    "connect/retry",
                    "{period_init_ms: 250, period_max_ms: 1000, period_increase_factor: 2}",
                )
                .map_err(|e| {
                    FlagError::of(
                        "--connect".to_string(),
                        format!("setting connect/retry: {e}"),
                    )
                })?;
        }
        let no_endpoint = config
            .get_json("connect/endpoints")
            .map(|j| j.replace(char::is_whitespace, "") == "[]")
            .unwrap_or(true);
        if mode == Mode::Client && no_endpoint {
            return Err(FlagError::of(
                "--connect".to_string(),
                "a client needs an endpoint, such as --connect tcp/127.0.0.1:7447".to_string(),
            ));
        }
        Ok(config)
    }
}

fn json_list(items: &[String]) -> String {
    serde_json::to_string(items).unwrap_or_else(|_| "[]".to_string())
}

/// An endpoint must be `PROTOCOL/ADDRESS`; zenoh checks the rest.
fn check_endpoint(flag: &str, endpoint: &str) -> Result<(), FlagError> {
    match endpoint.split_once('/') {
        Some((proto, addr)) if !proto.is_empty() && !addr.is_empty() => Ok(()),
        _ => Err(FlagError::of(
            flag.to_string(),
            format!(
                "invalid endpoint \"{endpoint}\": expected PROTOCOL/ADDRESS such as tcp/127.0.0.1:7447"
            ),
        )),
    }
}

/// The tokio runtime every networked process runs on: multi-thread, since
/// zenoh panics on a current-thread runtime, with `worker_threads` workers
/// (agents use one, to stay light at hundreds of processes per machine).
pub fn runtime(worker_threads: usize) -> std::io::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(worker_threads)
        .enable_all()
        .build()
}

/// Opens a session, naming the endpoints in the error.
pub async fn open(args: &ZenohArgs, default_mode: Mode) -> anyhow::Result<Session> {
    let config = args.config(default_mode)?;
    zenoh::open(config).await.map_err(|e| {
        anyhow::anyhow!(
            "opening a zenoh session (connect {:?}, listen {:?}): {e}",
            args.connect,
            args.listen
        )
    })
}

/// The replies of a query from [`ask_all`].
pub type Replies = zenoh::handlers::FifoChannelHandler<zenoh::query::Reply>;

/// Queries `key` with `payload`: every queryable, every reply, so that a
/// bogus answerer on the key can neither hide the real one nor shadow its
/// reply; replies come until `timeout` ([`next_reply`] reads them).
pub async fn ask_all(
    session: &Session,
    key: &str,
    payload: Vec<u8>,
    timeout: std::time::Duration,
) -> anyhow::Result<Replies> {
    session
        .get(key)
        .payload(payload)
        .target(zenoh::query::QueryTarget::All)
        .consolidation(zenoh::query::ConsolidationMode::None)
        .timeout(timeout)
        .await
        .map_err(|e| anyhow::anyhow!("querying {key}: {e}"))
}

/// The next reply of [`ask_all`]'s query, decoded (error replies skipped);
/// `None` once the query is over.
pub async fn next_reply(replies: &Replies) -> Option<Result<Message, DecodeError>> {
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            return Some(decode_sample(sample));
        }
    }
    None
}

/// Decodes a sample's payload, refusing anything over the codec's limit
/// before copying it.
pub fn decode_sample(sample: &Sample) -> Result<Message, DecodeError> {
    decode_payload(sample.payload())
}

/// Decodes a payload, refusing anything over the codec's limit before
/// copying it.
pub fn decode_payload(payload: &zenoh::bytes::ZBytes) -> Result<Message, DecodeError> {
    let len = payload.len();
    if len > MAX_MESSAGE_BYTES {
        return Err(DecodeError::TooLarge {
            len,
            limit: MAX_MESSAGE_BYTES,
        });
    }
    codec::decode(&payload.to_bytes(), MAX_MESSAGE_BYTES)
}

/// Encodes a message this process built. Every message the services build
/// is far below the codec's limit, so a failure is a bug worth an error.
pub fn encode(message: &Message) -> anyhow::Result<Vec<u8>> {
    Ok(codec::encode(message)?)
}

/// A publisher for allocations and announcements: blocking congestion
/// control (dropping one would change the run) and no batching delay.
pub async fn publisher(
    session: &Session,
    key: String,
) -> anyhow::Result<zenoh::pubsub::Publisher<'static>> {
    declare_publisher(session, key, true).await
}

/// A publisher for an agent's answers and reports: blocking congestion
/// control, like [`publisher`], but batched rather than express, so that a
/// put from a callback on the agent's single zenoh thread never waits for a
/// free batch (see [`AGENT_ZENOH_RUNTIME`]). On that thread the transmit
/// task sends the batch as soon as the callback returns, so batching adds
/// no delay: it only packs a report and the next answer into one write.
pub async fn batched_publisher(
    session: &Session,
    key: String,
) -> anyhow::Result<zenoh::pubsub::Publisher<'static>> {
    declare_publisher(session, key, false).await
}

async fn declare_publisher(
    session: &Session,
    key: String,
    express: bool,
) -> anyhow::Result<zenoh::pubsub::Publisher<'static>> {
    session
        .declare_publisher(key.clone())
        .congestion_control(CongestionControl::Block)
        .express(express)
        .await
        .map_err(|e| anyhow::anyhow!("declaring a publisher on {key}: {e}"))
}

/// Puts one message from a callback, or with a lock held: no await.
pub fn put_now(publisher: &zenoh::pubsub::Publisher<'_>, message: &Message) -> anyhow::Result<()> {
    let bytes = encode(message)?;
    publisher.put(bytes).wait().map_err(|e| {
        anyhow::anyhow!(
            "publishing a {} on {}: {e}",
            message.name(),
            publisher.key_expr()
        )
    })
}

/// Puts one message on a publisher.
pub async fn put(
    publisher: &zenoh::pubsub::Publisher<'_>,
    message: &Message,
) -> anyhow::Result<()> {
    let bytes = encode(message)?;
    publisher.put(bytes).await.map_err(|e| {
        anyhow::anyhow!(
            "publishing a {} on {}: {e}",
            message.name(),
            publisher.key_expr()
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_connection_flags_are_named() {
        let cases: &[(ZenohArgs, &str)] = &[
            (
                ZenohArgs {
                    mode: Some(Mode::Client),
                    ..ZenohArgs::default()
                },
                "--connect",
            ),
            (ZenohArgs::client("localhost"), "\"localhost\""),
            (
                ZenohArgs {
                    listen: vec!["tcp".to_string()],
                    ..ZenohArgs::default()
                },
                "--listen",
            ),
        ];
        for (args, word) in cases {
            let msg = args.config(Mode::Peer).expect_err(word).to_string();
            assert!(msg.contains(word), "{msg}");
        }
        assert!(ZenohArgs::client("tcp/127.0.0.1:7447")
            .config(Mode::Client)
            .is_ok());
    }

    #[test]
    fn a_client_tries_its_router_again_quickly_unless_its_file_says_otherwise() {
        let retry = |args: &ZenohArgs| {
            args.config(Mode::Client)
                .expect("a client's configuration")
                .get_json("connect/retry")
                .expect("connect/retry")
                .replace(char::is_whitespace, "")
        };
        let quick = retry(&ZenohArgs::client("tcp/127.0.0.1:7447"));
        assert!(
            quick.contains("\"period_init_ms\":250") && quick.contains("\"period_max_ms\":1000"),
            "{quick}"
        );
        let dir = tempfile::tempdir().expect("temp dir");
        let file = dir.path().join("z.json5");
        std::fs::write(
            &file,
            "{mode: \"client\", connect: {endpoints: [\"tcp/127.0.0.1:7447\"], retry: {period_init_ms: 3000, period_max_ms: 9000, period_increase_factor: 3}}}",
        )
        .expect("write");
        let own = retry(&ZenohArgs::default().with_config(&file));
        assert!(own.contains("\"period_init_ms\":3000"), "{own}");
    }
}
