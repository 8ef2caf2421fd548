//! Live Link UDP packets: encode/decode, rejection of malformed packets, and
//! a loopback receiver (127.0.0.1, ephemeral port; bounded waits).

use std::net::{Ipv4Addr, SocketAddr, UdpSocket};
use std::time::{Duration, Instant};
use travatar_core::drive::livelink_udp::{PACKET_VERSION, WIRE_COUNT, WIRE_NAMES};
use travatar_core::drive::{BlendshapeFrame, LiveLinkPacket, LiveLinkReceiver, PacketError, arkit};

/// Under `drive::` so that `cargo test -p travatar-core drive` runs them.
mod drive {
    use super::*;

    fn frame(base: f32) -> BlendshapeFrame {
        BlendshapeFrame {
            weights: std::array::from_fn(|i| base + i as f32 / 100.0),
            head: Some([0.1, -0.2, 0.3]),
            eyes: Some([[0.01, 0.02, 0.03], [-0.01, -0.02, -0.03]]),
            time: 12.5 + 0.25 / 60.0,
        }
    }

    fn packet(base: f32) -> LiveLinkPacket {
        LiveLinkPacket::from_frame(
            &frame(base),
            "iPhone",
            "9F1E6F7A-0A3B-4C1D-8E2F-1234567890AB",
            (60, 1),
        )
    }

    #[test]
    fn wire_names_are_the_arkit_names_and_rotations() {
        let mut a: Vec<String> = WIRE_NAMES[..52].iter().map(|s| s.to_string()).collect();
        let mut b: Vec<String> = arkit::NAMES.iter().map(|s| s.to_string()).collect();
        a.sort();
        b.sort();
        assert_eq!(a, b);
        assert_eq!(&WIRE_NAMES[52..55], &arkit::HEAD_NAMES);
        assert_eq!(WIRE_NAMES[55..].to_vec(), arkit::EYE_NAMES.concat());
        // The documented difference between the wire and CSV orders.
        assert_eq!((WIRE_NAMES[15], WIRE_NAMES[16]), ("JawLeft", "JawRight"));
        assert_eq!(
            (arkit::NAMES[15], arkit::NAMES[16]),
            ("JawRight", "JawLeft")
        );
    }

    #[test]
    fn layout_is_as_documented() {
        let p = packet(0.0);
        let bytes = p.encode().unwrap();
        let id = p.device_id.as_bytes();
        let name = p.subject_name.as_bytes();
        assert_eq!(
            bytes.len(),
            1 + 4 + id.len() + 4 + name.len() + 16 + 1 + 4 * 61
        );
        assert_eq!(bytes[0], PACKET_VERSION);
        assert_eq!(&bytes[1..5], &(id.len() as i32).to_be_bytes());
        assert_eq!(&bytes[5..5 + id.len()], id);
        let mut at = 5 + id.len();
        assert_eq!(&bytes[at..at + 4], &(name.len() as i32).to_be_bytes());
        at += 4 + name.len();
        // Frame time: 12.5 s + a quarter frame at 60 fps = frame 750, sub-frame 0.25.
        assert_eq!(
            i32::from_be_bytes(bytes[at..at + 4].try_into().unwrap()),
            750
        );
        let sub = f32::from_be_bytes(bytes[at + 4..at + 8].try_into().unwrap());
        assert!((sub - 0.25).abs() < 1e-3, "{sub}");
        assert_eq!(
            i32::from_be_bytes(bytes[at + 8..at + 12].try_into().unwrap()),
            60
        );
        assert_eq!(
            i32::from_be_bytes(bytes[at + 12..at + 16].try_into().unwrap()),
            1
        );
        at += 16;
        assert_eq!(bytes[at] as usize, WIRE_COUNT);
        at += 1;
        let value =
            |w: usize| f32::from_be_bytes(bytes[at + 4 * w..at + 4 * w + 4].try_into().unwrap());
        // Wire value 15 is JawLeft, which is arkit index 16 (weight 0.16).
        let f = frame(0.0);
        assert_eq!(value(15), f.weight("JawLeft").unwrap());
        assert_eq!(value(15), f.weights[16]);
        assert_eq!(value(21), f.weight("MouthLeft").unwrap());
        assert_eq!(value(52), 0.1);
        assert_eq!(value(60), -0.03);
    }

    #[test]
    fn round_trip() {
        let p = packet(0.2);
        let bytes = p.encode().unwrap();
        let q = LiveLinkPacket::decode(&bytes).unwrap();
        assert_eq!(p, q);
        let f = q.to_frame();
        let want = frame(0.2);
        assert_eq!(f.weights, want.weights);
        assert_eq!(f.head, want.head);
        assert_eq!(f.eyes, want.eyes);
        assert!(
            (f.time - want.time).abs() < 1e-6,
            "{} vs {}",
            f.time,
            want.time
        );
        assert_eq!(q.fps(), Some(60.0));
    }

    #[test]
    fn a_short_packet_has_no_rotations() {
        let mut p = packet(0.0);
        p.values.truncate(52);
        let q = LiveLinkPacket::decode(&p.encode().unwrap()).unwrap();
        let f = q.to_frame();
        assert_eq!(f.head, None);
        assert_eq!(f.eyes, None);
        assert_eq!(f.weights, frame(0.0).weights);
    }

    #[test]
    fn malformed_packets_are_errors() {
        let good = packet(0.1).encode().unwrap();
        // Every truncation is an error, never a panic.
        for n in 0..good.len() {
            assert!(
                LiveLinkPacket::decode(&good[..n]).is_err(),
                "{n} bytes decoded"
            );
        }
        assert!(matches!(
            LiveLinkPacket::decode(&good[..good.len() - 1]),
            Err(PacketError::Truncated { .. })
        ));
        // Trailing bytes.
        let mut long = good.clone();
        long.push(0);
        assert_eq!(LiveLinkPacket::decode(&long), Err(PacketError::Trailing(1)));
        // Wrong version.
        let mut v = good.clone();
        v[0] = 5;
        assert_eq!(LiveLinkPacket::decode(&v), Err(PacketError::Version(5)));
        // Negative and oversized string lengths.
        for len in [-1i32, i32::MAX, 10_000] {
            let mut s = good.clone();
            s[1..5].copy_from_slice(&len.to_be_bytes());
            assert!(
                matches!(
                    LiveLinkPacket::decode(&s),
                    Err(PacketError::StringLength { .. })
                ),
                "{len}"
            );
        }
        // Too many values.
        let p = packet(0.0);
        let count_at = 1 + 4 + p.device_id.len() + 4 + p.subject_name.len() + 16;
        let mut c = good.clone();
        c[count_at] = 62;
        assert_eq!(LiveLinkPacket::decode(&c), Err(PacketError::Count(62)));
        // A NaN value.
        let mut nan = good.clone();
        nan[count_at + 1..count_at + 5].copy_from_slice(&f32::NAN.to_be_bytes());
        assert!(matches!(
            LiveLinkPacket::decode(&nan),
            Err(PacketError::NotFinite { index: 0, .. })
        ));
        // Random garbage of every length up to 800 bytes: no panic.
        let mut x = 0x1234_5678u32;
        for n in 0..800 {
            let data: Vec<u8> = (0..n)
                .map(|_| {
                    x ^= x << 13;
                    x ^= x >> 17;
                    x ^= x << 5;
                    x as u8
                })
                .collect();
            let _ = LiveLinkPacket::decode(&data);
        }
        // Encoding more than 61 values is refused.
        let mut big = packet(0.0);
        big.values.push(0.0);
        assert_eq!(big.encode(), Err(PacketError::Count(62)));
    }

    #[test]
    fn rate_without_denominator() {
        let mut p = packet(0.0);
        p.rate = (30, 0);
        p.frame_number = 45;
        p.subframe = 0.0;
        assert_eq!(p.fps(), Some(30.0));
        assert!((p.seconds() - 1.5).abs() < 1e-12);
        p.rate = (0, 0);
        assert_eq!(p.fps(), None);
        assert_eq!(p.seconds(), 0.0);
    }

    /// Polls `f` every 5 ms until it returns `Some`, for at most `limit`.
    fn wait_for<T>(limit: Duration, mut f: impl FnMut() -> Option<T>) -> Option<T> {
        let start = Instant::now();
        while start.elapsed() < limit {
            if let Some(v) = f() {
                return Some(v);
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        None
    }

    #[test]
    fn loopback_receiver_keeps_the_newest_frame() {
        let rx = LiveLinkReceiver::bind_addr(SocketAddr::from((Ipv4Addr::LOCALHOST, 0))).unwrap();
        let to = rx.local_addr();
        assert!(to.ip().is_loopback());
        assert_ne!(to.port(), 0);
        assert!(rx.latest().is_none());
        let tx = UdpSocket::bind((Ipv4Addr::LOCALHOST, 0)).unwrap();

        // A malformed packet is counted, not fatal.
        tx.send_to(b"not a live link packet", to).unwrap();
        let stats = wait_for(Duration::from_secs(5), || {
            let s = rx.stats();
            (s.malformed >= 1).then_some(s)
        })
        .expect("malformed packet counted within 5 s");
        assert!(stats.last_error.unwrap().contains("127.0.0.1"));
        assert!(rx.latest().is_none());

        // Frames arrive; the newest is kept.
        for k in 0..5 {
            let bytes = packet(k as f32 * 0.1).encode().unwrap();
            tx.send_to(&bytes, to).unwrap();
        }
        let want = frame(0.4).weights;
        let got = wait_for(Duration::from_secs(5), || {
            rx.latest().filter(|f| f.weights == want)
        })
        .expect("newest frame within 5 s");
        assert_eq!(got.head, Some([0.1, -0.2, 0.3]));
        let (p, _) = rx.latest_packet().unwrap();
        assert_eq!(p.subject_name, "iPhone");
        let s = rx.stats();
        assert_eq!(s.packets, 5);
        assert_eq!(s.malformed, 1);
        assert!(s.last_io_error.is_none());

        // Dropping stops the thread (bounded by the poll interval).
        let t = Instant::now();
        drop(rx);
        assert!(t.elapsed() < Duration::from_secs(2));
    }
}
