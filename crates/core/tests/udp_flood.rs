//! The Live Link receiver under a flood: valid packets at 10x the phone's
//! rate (600/s) with malformed ones mixed in (a fifth more), on loopback
//! (127.0.0.1, ephemeral port), for `TRAVATAR_UDP_FLOOD_SECS` seconds
//! (default 5; `TRAVATAR_UDP_FLOOD_SECS=60` runs the minute of the
//! reliability issue). The receiver keeps only the newest packet: it is the
//! last valid one sent, the counters add up to what was sent, no socket
//! error is seen and the process's resident memory stays flat. Run with
//! `--nocapture` to see the figures.

use std::net::{Ipv4Addr, SocketAddr, UdpSocket};
use std::time::{Duration, Instant};
use travatar_core::drive::livelink_udp::{PACKET_VERSION, WIRE_COUNT};
use travatar_core::drive::{LiveLinkPacket, LiveLinkReceiver};

/// Under `drive::` so that `cargo test -p travatar-core drive` runs it.
mod drive {
    use super::*;

    /// The phone's rate times ten.
    const VALID_PER_SECOND: u32 = 600;
    /// One malformed packet after every this many valid ones.
    const VALID_PER_MALFORMED: u64 = 5;

    /// Resident set size of this process in bytes (`/proc/self/statm`,
    /// 4 KiB pages), where there is a `/proc`.
    fn rss() -> Option<u64> {
        let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
        let pages: u64 = statm.split_whitespace().nth(1)?.parse().ok()?;
        Some(pages * 4096)
    }

    fn packet(k: u64) -> LiveLinkPacket {
        LiveLinkPacket {
            version: PACKET_VERSION,
            device_id: "9F1E6F7A-0A3B-4C1D-8E2F-1234567890AB".into(),
            subject_name: "iPhone".into(),
            frame_number: (k % i32::MAX as u64) as i32,
            subframe: 0.0,
            rate: (60, 1),
            values: (0..WIRE_COUNT)
                .map(|w| ((k + w as u64) % 1000) as f32 / 1000.0)
                .collect(),
        }
    }

    /// The `k`-th malformed packet: each kind of bad input in turn.
    fn malformed(k: u64, good: &[u8]) -> Vec<u8> {
        let mut b = good.to_vec();
        match k % 8 {
            0 => b.truncate(good.len() / 2),
            1 => b[0] = PACKET_VERSION.wrapping_add(1),
            2 => b.push(0),
            3 => b.clear(),
            // Larger than the receiver's buffer: read cut short, rejected.
            4 => b.resize(4000, 0xAB),
            // An oversized string length.
            5 => b[1..5].copy_from_slice(&i32::MAX.to_be_bytes()),
            // A NaN as the last value.
            6 => {
                let n = b.len();
                b[n - 4..].copy_from_slice(&f32::NAN.to_be_bytes());
            }
            _ => {
                let mut x = 0x9E37_79B9u32 ^ k as u32;
                b = (0..(k % 900) as usize)
                    .map(|_| {
                        x ^= x << 13;
                        x ^= x >> 17;
                        x ^= x << 5;
                        x as u8
                    })
                    .collect();
            }
        }
        b
    }

    #[test]
    fn a_flood_of_live_link_packets_keeps_memory_flat_and_the_newest_frame() {
        let secs: f64 = std::env::var("TRAVATAR_UDP_FLOOD_SECS")
            .ok()
            .map(|s| {
                s.parse()
                    .expect("TRAVATAR_UDP_FLOOD_SECS: a number of seconds")
            })
            .unwrap_or(5.0);
        let rx = LiveLinkReceiver::bind_addr(SocketAddr::from((Ipv4Addr::LOCALHOST, 0))).unwrap();
        let to = rx.local_addr();
        assert!(to.ip().is_loopback());
        let tx = UdpSocket::bind((Ipv4Addr::LOCALHOST, 0)).unwrap();

        let period = Duration::from_secs_f64(1.0 / VALID_PER_SECOND as f64);
        let duration = Duration::from_secs_f64(secs);
        let warm_up = duration.mul_f64(0.1).min(Duration::from_secs(1));
        let (mut valid, mut bad) = (0u64, 0u64);
        let mut last_valid = None;
        let mut rss_before = None;
        let start = Instant::now();
        let mut next = start;
        while start.elapsed() < duration {
            let p = packet(valid);
            let bytes = p.encode().unwrap();
            tx.send_to(&bytes, to).unwrap();
            valid += 1;
            last_valid = Some(p);
            if valid % VALID_PER_MALFORMED == 0 {
                tx.send_to(&malformed(bad, &bytes), to).unwrap();
                bad += 1;
            }
            if rss_before.is_none() && start.elapsed() >= warm_up {
                rss_before = Some(rss());
            }
            next += period;
            let now = Instant::now();
            if next > now {
                std::thread::sleep(next - now);
            } else if now - next > Duration::from_millis(50) {
                // Descheduled: keep the rate, do not send a burst.
                next = now;
            }
        }
        let sent_for = start.elapsed().as_secs_f64();
        let last_valid = last_valid.expect("at least one packet sent");

        // Let the receiver drain its socket.
        let t = Instant::now();
        let mut stats = rx.stats();
        while stats.packets + stats.malformed < valid + bad && t.elapsed() < Duration::from_secs(10)
        {
            std::thread::sleep(Duration::from_millis(10));
            stats = rx.stats();
        }
        let rss_after = rss();
        let rss_before = rss_before.flatten();
        eprintln!(
            "udp flood {sent_for:.1} s: sent {valid} valid ({:.0}/s) + {bad} malformed; decoded {}, malformed {}; RSS {:?} -> {:?} bytes",
            valid as f64 / sent_for,
            stats.packets,
            stats.malformed,
            rss_before,
            rss_after
        );

        assert!(stats.last_io_error.is_none(), "{stats:?}");
        assert!(
            stats.packets <= valid && stats.malformed <= bad,
            "{stats:?}"
        );
        assert!(bad == 0 || stats.last_error.is_some(), "{stats:?}");
        // Loopback may drop a datagram when the machine is loaded, no more.
        let got = stats.packets + stats.malformed;
        assert!(
            got as f64 >= 0.95 * (valid + bad) as f64,
            "only {got} of {} datagrams arrived: {stats:?}",
            valid + bad
        );
        // The newest packet kept is the last valid one sent (a malformed one
        // after it changes nothing). Where loopback dropped that very
        // datagram, it is sent again.
        let (mut newest, _) = rx.latest_packet().expect("a packet was kept");
        let t = Instant::now();
        while newest != last_valid && t.elapsed() < Duration::from_secs(5) {
            assert!(
                stats.packets < valid,
                "{newest:?} kept, not the last one sent"
            );
            tx.send_to(&last_valid.encode().unwrap(), to).unwrap();
            std::thread::sleep(Duration::from_millis(20));
            newest = rx.latest_packet().unwrap().0;
        }
        assert_eq!(newest, last_valid);
        assert_eq!(rx.latest(), Some(newest.to_frame()));
        // Memory flat: the receiver holds one packet and one buffer.
        if let (Some(b), Some(a)) = (rss_before, rss_after) {
            assert!(
                a <= b + 8 * 1024 * 1024,
                "resident memory grew from {b} to {a} bytes"
            );
        }
        let t = Instant::now();
        drop(rx);
        assert!(t.elapsed() < Duration::from_secs(2));
    }
}
