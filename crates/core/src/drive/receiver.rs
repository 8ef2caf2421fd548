//! A Live Link Face UDP listener: a background thread that receives packets
//! ([`super::livelink_udp`]) and keeps the newest frame.
//!
//! ```no_run
//! use travatar_core::drive::LiveLinkReceiver;
//! let rx = LiveLinkReceiver::bind(travatar_core::drive::DEFAULT_PORT)?;
//! // ... once per rendered frame:
//! if let Some(frame) = rx.latest() {
//!     let _jaw = frame.weight("JawOpen");
//! }
//! # Ok::<(), std::io::Error>(())
//! ```
//!
//! Malformed packets are skipped and counted ([`ReceiverStats`]), with the
//! last one's reason kept for the caller to log. The thread stops when the
//! receiver is dropped (it polls a stop flag every [`POLL_INTERVAL`]).

use super::BlendshapeFrame;
use super::livelink_udp::LiveLinkPacket;
use std::io;
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The app's default target port.
pub const DEFAULT_PORT: u16 = 11111;

/// How often the thread checks whether it should stop (the socket's read
/// timeout).
pub const POLL_INTERVAL: Duration = Duration::from_millis(20);

/// Counters of a [`LiveLinkReceiver`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ReceiverStats {
    /// Packets decoded.
    pub packets: u64,
    /// Packets rejected as malformed.
    pub malformed: u64,
    /// Why the last malformed packet was rejected, with its sender.
    pub last_error: Option<String>,
    /// The last socket error other than a timeout, if any (the thread keeps
    /// listening).
    pub last_io_error: Option<String>,
}

#[derive(Default)]
struct Shared {
    latest: Option<(LiveLinkPacket, BlendshapeFrame, Instant)>,
    stats: ReceiverStats,
}

/// Listens for Live Link Face packets on a UDP socket (module docs).
pub struct LiveLinkReceiver {
    shared: Arc<Mutex<Shared>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    addr: SocketAddr,
}

fn lock(m: &Mutex<Shared>) -> MutexGuard<'_, Shared> {
    // The thread never panics while holding the lock; recover anyway.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl LiveLinkReceiver {
    /// Listens on `0.0.0.0:port` (every IPv4 interface; 0 picks a free port,
    /// see [`LiveLinkReceiver::local_addr`]).
    pub fn bind(port: u16) -> io::Result<LiveLinkReceiver> {
        LiveLinkReceiver::bind_addr(SocketAddr::V4(SocketAddrV4::new(
            Ipv4Addr::UNSPECIFIED,
            port,
        )))
    }

    /// Listens on `addr` (e.g. `127.0.0.1:0` for loopback only).
    pub fn bind_addr(addr: SocketAddr) -> io::Result<LiveLinkReceiver> {
        let socket = UdpSocket::bind(addr)?;
        socket.set_read_timeout(Some(POLL_INTERVAL))?;
        let addr = socket.local_addr()?;
        let shared = Arc::new(Mutex::new(Shared::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (shared, stop) = (shared.clone(), stop.clone());
            std::thread::Builder::new()
                .name(format!("livelink-udp-{}", addr.port()))
                .spawn(move || listen(socket, &shared, &stop))?
        };
        Ok(LiveLinkReceiver {
            shared,
            stop,
            thread: Some(thread),
            addr,
        })
    }

    /// The address the socket is bound to (with the actual port).
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// The newest frame received, if any.
    pub fn latest(&self) -> Option<BlendshapeFrame> {
        lock(&self.shared).latest.as_ref().map(|l| l.1)
    }

    /// The newest packet received (subject name, device id, raw values) and
    /// when it arrived.
    pub fn latest_packet(&self) -> Option<(LiveLinkPacket, Instant)> {
        lock(&self.shared)
            .latest
            .as_ref()
            .map(|l| (l.0.clone(), l.2))
    }

    /// The counters so far.
    pub fn stats(&self) -> ReceiverStats {
        lock(&self.shared).stats.clone()
    }
}

impl Drop for LiveLinkReceiver {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn listen(socket: UdpSocket, shared: &Mutex<Shared>, stop: &AtomicBool) {
    // Larger than any valid packet (LLV's maximum is 774 bytes), so an
    // oversized datagram is read whole and rejected as having trailing bytes.
    let mut buf = vec![0u8; 2048];
    while !stop.load(Ordering::Relaxed) {
        match socket.recv_from(&mut buf) {
            Ok((n, from)) => {
                let result = LiveLinkPacket::decode(&buf[..n]);
                let mut s = lock(shared);
                match result {
                    Ok(p) => {
                        let f = p.to_frame();
                        s.stats.packets += 1;
                        s.latest = Some((p, f, Instant::now()));
                    }
                    Err(e) => {
                        s.stats.malformed += 1;
                        s.stats.last_error =
                            Some(format!("malformed Live Link packet from {from}: {e}"));
                    }
                }
            }
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock
                        | io::ErrorKind::TimedOut
                        | io::ErrorKind::Interrupted
                ) => {}
            Err(e) => {
                lock(shared).stats.last_io_error = Some(e.to_string());
                // Do not spin on a persistent error.
                std::thread::sleep(POLL_INTERVAL);
            }
        }
    }
}
