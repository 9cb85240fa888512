//! A fault-injecting TCP proxy, on std threads: every accepted connection
//! gets one of its own to the upstream, and each direction's chunks are
//! delayed (a base delay plus a seeded jitter, order kept: a chunk never
//! leaves before the one read before it) and stalled now and then (the
//! writer of one direction stops for a while, its peer's socket buffers
//! fill, then it goes on with everything it held). Nothing is dropped or
//! altered: what a process sends arrives, late. A cutting proxy
//! ([`Proxy::cutting`]) forwards at once and instead closes a link at the
//! moment it would carry given bytes; a late one
//! ([`Proxy::cutting_one_late`]) holds those bytes on one link a while
//! first, then closes it and turns its client away for a while more.

use std::io::{ErrorKind, Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{channel, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// What the proxy does to the traffic.
#[derive(Clone, Copy, Debug)]
pub struct Faults {
    /// Every chunk's delay is `delay ± jitter`, uniformly.
    pub delay: Duration,
    pub jitter: Duration,
    /// Every `stall_every`, one direction of each connection (alternately)
    /// stops for `stall_for`.
    pub stall_every: Duration,
    pub stall_for: Duration,
    pub seed: u64,
}

/// What went through, for the test to see that it did.
#[derive(Default, Debug)]
pub struct Counters {
    pub connections: AtomicU64,
    pub chunks: AtomicU64,
    pub bytes: AtomicU64,
    pub stalls: AtomicU64,
    /// Connections closed by a [`Cut`].
    pub cuts: AtomicU64,
    /// Connections accepted (numbered from 1 in this order), whether or
    /// not their upstream connection was made.
    pub accepted: AtomicU64,
    /// Connections closed at once, in a [`Cut`]'s time of refusal.
    pub refused: AtomicU64,
}

/// Closes the downstream link (upstream to client) of every connection,
/// both halves, just before it would carry `pattern`, dropping the chunk
/// that holds it. Only the connections open when the first cut is made
/// are cut: a client that connects again gets through.
pub struct Cut {
    pattern: Vec<u8>,
    /// The connections numbered up to this are cut (all of them until the
    /// first cut).
    up_to: AtomicU64,
    /// How long a link that met the pattern goes on, carrying nothing
    /// more down, before it is closed.
    hold: Duration,
    /// A new connection from when the pattern is met until `refuse` after
    /// the cut (`hold` then `refuse`) is closed at once.
    refuse: Duration,
    /// At most this many links are cut (the first to meet the pattern);
    /// the others carry it on.
    most: u64,
    taken: AtomicU64,
    /// When the pattern was first met.
    pub seen: Mutex<Option<Instant>>,
    /// When each connection let through after the pattern was met was
    /// accepted.
    pub back: Mutex<Vec<Instant>>,
}

impl Cut {
    fn new(pattern: Vec<u8>, hold: Duration, refuse: Duration, most: u64) -> Cut {
        assert!(!pattern.is_empty(), "a cut needs a pattern");
        Cut {
            pattern,
            up_to: AtomicU64::new(u64::MAX),
            hold,
            refuse,
            most,
            taken: AtomicU64::new(0),
            seen: Mutex::new(None),
            back: Mutex::default(),
        }
    }

    /// Whether a connection accepted `now` is turned away; if not, and the
    /// pattern was met, it is a client back.
    fn refuses(&self, now: Instant) -> bool {
        let Some(seen) = *self.seen.lock().expect("seen") else {
            return false;
        };
        if now < seen + self.hold + self.refuse {
            return true;
        }
        self.back.lock().expect("back").push(now);
        false
    }
}

/// xorshift64*: small, seeded, good enough for jitter.
struct Rng(u64);

impl Rng {
    fn new(seed: u64) -> Rng {
        // splitmix64 of the seed, so that neighbouring seeds differ, and
        // never the all-zero state.
        let mut z = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        Rng((z ^ (z >> 31)) | 1)
    }

    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// Uniform in `[0, bound]` microseconds.
    fn micros(&mut self, bound: Duration) -> Duration {
        let b = bound.as_micros() as u64;
        Duration::from_micros(self.next() % (b + 1))
    }
}

enum Chunk {
    Data(Instant, Vec<u8>),
    Eof,
}

pub struct Proxy {
    pub addr: SocketAddr,
    pub counters: Arc<Counters>,
    /// The cut of a cutting proxy.
    pub cut: Option<Arc<Cut>>,
    stop: Arc<AtomicBool>,
    streams: Arc<Mutex<Vec<TcpStream>>>,
    accept: Option<JoinHandle<()>>,
}

impl Proxy {
    /// Listens on `listen` (port 0: one from the OS) and forwards every
    /// connection to `upstream` with `faults`.
    pub fn start(listen: SocketAddr, upstream: SocketAddr, faults: Faults) -> Proxy {
        Proxy::with_cut(listen, upstream, faults, None)
    }

    /// A proxy that forwards at once, with no delay and no stall, and
    /// cuts each connection open then at the first `pattern` sent down it.
    pub fn cutting(listen: SocketAddr, upstream: SocketAddr, pattern: Vec<u8>) -> Proxy {
        let cut = Cut::new(pattern, Duration::ZERO, Duration::ZERO, u64::MAX);
        Proxy::cut_by(listen, upstream, cut)
    }

    /// A cutting proxy that cuts one link only, the first to meet
    /// `pattern`: it carries nothing more down for `hold` (the pattern's
    /// chunk is never delivered) and is then closed; new connections from
    /// the moment the pattern is met until `refuse` after the cut are
    /// closed at once.
    pub fn cutting_one_late(
        listen: SocketAddr,
        upstream: SocketAddr,
        pattern: Vec<u8>,
        hold: Duration,
        refuse: Duration,
    ) -> Proxy {
        Proxy::cut_by(listen, upstream, Cut::new(pattern, hold, refuse, 1))
    }

    fn cut_by(listen: SocketAddr, upstream: SocketAddr, cut: Cut) -> Proxy {
        let never = Duration::from_secs(365 * 24 * 3600);
        let faults = Faults {
            delay: Duration::ZERO,
            jitter: Duration::ZERO,
            stall_every: never,
            stall_for: Duration::ZERO,
            seed: 0,
        };
        Proxy::with_cut(listen, upstream, faults, Some(Arc::new(cut)))
    }

    fn with_cut(
        listen: SocketAddr,
        upstream: SocketAddr,
        faults: Faults,
        cut: Option<Arc<Cut>>,
    ) -> Proxy {
        let listener =
            TcpListener::bind(listen).unwrap_or_else(|e| panic!("proxy: binding {listen}: {e}"));
        listener
            .set_nonblocking(true)
            .expect("nonblocking listener");
        let addr = listener.local_addr().expect("proxy address");
        let counters = Arc::new(Counters::default());
        let stop = Arc::new(AtomicBool::new(false));
        let streams: Arc<Mutex<Vec<TcpStream>>> = Arc::default();
        let accept = {
            let (counters, stop, streams) = (counters.clone(), stop.clone(), streams.clone());
            let cut = cut.clone();
            std::thread::spawn(move || {
                while !stop.load(Ordering::SeqCst) {
                    match listener.accept() {
                        Ok((client, _))
                            if cut.as_ref().is_some_and(|c| c.refuses(Instant::now())) =>
                        {
                            counters.refused.fetch_add(1, Ordering::SeqCst);
                            let _ = client.shutdown(Shutdown::Both);
                        }
                        Ok((client, _)) => {
                            let n = counters.accepted.fetch_add(1, Ordering::SeqCst) + 1;
                            let _ = client.set_nonblocking(false);
                            let link = Link {
                                upstream,
                                faults,
                                n,
                                cut: cut.clone(),
                            };
                            connect(client, &link, &counters, &stop, &streams);
                        }
                        Err(e) if e.kind() == ErrorKind::WouldBlock => {
                            std::thread::sleep(Duration::from_millis(5))
                        }
                        Err(e) => {
                            eprintln!("proxy: accept: {e}");
                            std::thread::sleep(Duration::from_millis(50))
                        }
                    }
                }
            })
        };
        Proxy {
            addr,
            counters,
            cut,
            stop,
            streams,
            accept: Some(accept),
        }
    }

    /// Stops accepting and closes every connection (both halves).
    pub fn stop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        for s in self.streams.lock().expect("streams").drain(..) {
            let _ = s.shutdown(Shutdown::Both);
        }
        if let Some(h) = self.accept.take() {
            let _ = h.join();
        }
    }
}

impl Drop for Proxy {
    fn drop(&mut self) {
        self.stop();
    }
}

/// What one proxied connection is: where it goes, what is done to it,
/// and its number (from 1, in the order accepted).
struct Link {
    upstream: SocketAddr,
    faults: Faults,
    n: u64,
    cut: Option<Arc<Cut>>,
}

/// One proxied connection: its upstream, and a reader and a writer thread
/// per direction.
fn connect(
    client: TcpStream,
    link: &Link,
    counters: &Arc<Counters>,
    stop: &Arc<AtomicBool>,
    streams: &Arc<Mutex<Vec<TcpStream>>>,
) {
    let Link {
        upstream,
        faults,
        n,
        ..
    } = *link;
    let server = match TcpStream::connect_timeout(&upstream, Duration::from_secs(5)) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("proxy: connecting to {upstream}: {e}");
            let _ = client.shutdown(Shutdown::Both);
            return;
        }
    };
    counters.connections.fetch_add(1, Ordering::SeqCst);
    for s in [&client, &server] {
        let _ = s.set_nodelay(true);
        if let Ok(c) = s.try_clone() {
            streams.lock().expect("streams").push(c);
        }
    }
    let clone = |s: &TcpStream| s.try_clone().expect("clone a socket");
    // Upstream stalls first, after one period; downstream half a period
    // later, then each every two periods: one direction every period.
    let directions = [
        (clone(&client), clone(&server), 0u64, faults.stall_every),
        (clone(&server), clone(&client), 1, faults.stall_every * 2),
    ];
    for (from, to, dir, first_stall) in directions {
        let (tx, rx) = channel();
        let mut rng = Rng::new(faults.seed ^ (n << 1) ^ dir);
        let (c, s) = (counters.clone(), stop.clone());
        // Only what comes down from upstream is cut.
        let cut = link
            .cut
            .clone()
            .filter(|_| dir == 1)
            .map(|cut| Cutter::new(cut, n, clone(&client)));
        std::thread::spawn(move || read_side(from, tx, faults, &mut rng, cut, &c, &s));
        let (c, s) = (counters.clone(), stop.clone());
        std::thread::spawn(move || write_side(to, rx, faults, first_stall, &c, &s));
    }
}

/// A [`Cut`] on one connection's downstream: the bytes seen last (a
/// pattern may straddle two reads) and the client's socket to close.
struct Cutter {
    cut: Arc<Cut>,
    n: u64,
    client: TcpStream,
    tail: Vec<u8>,
}

impl Cutter {
    fn new(cut: Arc<Cut>, n: u64, client: TcpStream) -> Cutter {
        Cutter {
            cut,
            n,
            client,
            tail: Vec::new(),
        }
    }

    /// Whether `chunk` completes the pattern on a connection still to be
    /// cut: if so the connection is closed, both ways, and counted.
    fn cuts(&mut self, chunk: &[u8], server: &TcpStream, counters: &Counters) -> bool {
        let pattern = &self.cut.pattern;
        self.tail.extend_from_slice(chunk);
        let found = self.tail.windows(pattern.len()).any(|w| w == &pattern[..]);
        let keep = self.tail.len().min(pattern.len() - 1);
        self.tail.drain(..self.tail.len() - keep);
        if !found {
            return false;
        }
        // The first cut closes the set of connections to cut: the ones
        // accepted so far.
        let open = counters.accepted.load(Ordering::SeqCst);
        if self
            .cut
            .up_to
            .compare_exchange(u64::MAX, open, Ordering::SeqCst, Ordering::SeqCst)
            .is_ok()
        {
            *self.cut.seen.lock().expect("seen") = Some(Instant::now());
        }
        if self.n > self.cut.up_to.load(Ordering::SeqCst)
            || self.cut.taken.fetch_add(1, Ordering::SeqCst) >= self.cut.most
        {
            return false;
        }
        // Nothing more goes down meanwhile: this is the link's one reader.
        std::thread::sleep(self.cut.hold);
        counters.cuts.fetch_add(1, Ordering::SeqCst);
        let _ = self.client.shutdown(Shutdown::Both);
        let _ = server.shutdown(Shutdown::Both);
        true
    }
}

fn read_side(
    mut from: TcpStream,
    tx: Sender<Chunk>,
    faults: Faults,
    rng: &mut Rng,
    mut cut: Option<Cutter>,
    counters: &Counters,
    stop: &AtomicBool,
) {
    let mut buf = vec![0u8; 64 * 1024];
    let mut last = Instant::now();
    loop {
        if stop.load(Ordering::SeqCst) {
            return;
        }
        match from.read(&mut buf) {
            Ok(0) | Err(_) => {
                let _ = tx.send(Chunk::Eof);
                return;
            }
            Ok(k)
                if cut
                    .as_mut()
                    .is_some_and(|c| c.cuts(&buf[..k], &from, counters)) =>
            {
                let _ = tx.send(Chunk::Eof);
                return;
            }
            Ok(k) => {
                let delay =
                    faults.delay.saturating_sub(faults.jitter) + rng.micros(faults.jitter * 2);
                // Order kept: never before the previous chunk.
                let due = (Instant::now() + delay).max(last);
                last = due;
                counters.chunks.fetch_add(1, Ordering::Relaxed);
                counters.bytes.fetch_add(k as u64, Ordering::Relaxed);
                if tx.send(Chunk::Data(due, buf[..k].to_vec())).is_err() {
                    return;
                }
            }
        }
    }
}

fn write_side(
    mut to: TcpStream,
    rx: Receiver<Chunk>,
    faults: Faults,
    first_stall: Duration,
    counters: &Counters,
    stop: &AtomicBool,
) {
    let mut next_stall = Instant::now() + first_stall;
    loop {
        let chunk = match rx.recv_timeout(Duration::from_millis(100)) {
            Ok(c) => c,
            Err(RecvTimeoutError::Timeout) => {
                if stop.load(Ordering::SeqCst) {
                    return;
                }
                continue;
            }
            Err(RecvTimeoutError::Disconnected) => return,
        };
        match chunk {
            Chunk::Eof => {
                let _ = to.shutdown(Shutdown::Write);
                return;
            }
            Chunk::Data(due, bytes) => {
                let now = Instant::now();
                if now >= next_stall {
                    counters.stalls.fetch_add(1, Ordering::Relaxed);
                    std::thread::sleep(faults.stall_for);
                    next_stall = Instant::now() + faults.stall_every * 2;
                } else if due > now {
                    std::thread::sleep(due - now);
                }
                if stop.load(Ordering::SeqCst) || to.write_all(&bytes).is_err() {
                    let _ = to.shutdown(Shutdown::Both);
                    return;
                }
            }
        }
    }
}
