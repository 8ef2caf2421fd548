//! Replays a Live Link Face CSV over UDP in the app's packet format, in real
//! time, looping, e.g. to drive a receiver without a phone.
//!
//! ```text
//! cargo run -p travatar-core --example livelink_replay -- CLIP.csv [HOST:PORT] [SECONDS]
//! ```
//!
//! HOST:PORT defaults to `127.0.0.1:11111`; SECONDS (default: one pass of
//! the clip) bounds the run. Packets go out at the clip's frame rate.

use std::net::UdpSocket;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};
use travatar_core::drive::{CsvClip, CsvOptions, LiveLinkPacket};

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.is_empty() || args.len() > 3 || args[0].starts_with('-') {
        eprintln!("usage: livelink_replay CLIP.csv [HOST:PORT] [SECONDS]");
        return ExitCode::from(2);
    }
    let to = args.get(1).map_or("127.0.0.1:11111", |s| s.as_str());
    let clip = match CsvClip::load(&PathBuf::from(&args[0]), &CsvOptions::default()) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    for w in clip.warnings() {
        eprintln!("warning: {w}");
    }
    let seconds = match args.get(2).map(|s| s.parse::<f64>()) {
        None => clip.duration(),
        Some(Ok(s)) if s.is_finite() && s >= 0.0 => s,
        Some(_) => {
            eprintln!("SECONDS {:?} is not a duration", args[2]);
            return ExitCode::from(2);
        }
    };
    let socket = match UdpSocket::bind("0.0.0.0:0") {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: cannot open a UDP socket: {e}");
            return ExitCode::FAILURE;
        }
    };
    let rate = (clip.fps().round().max(1.0) as i32, 1);
    let dt = 1.0 / clip.fps();
    let start = Instant::now();
    let mut sent = 0u64;
    loop {
        let t = sent as f64 * dt;
        if t >= seconds {
            break;
        }
        let mut frame = clip.sample(t, true, 1.0);
        frame.time = clip.start_seconds() + t;
        let bytes = LiveLinkPacket::from_frame(&frame, "travatar-replay", "travatar-replay", rate)
            .encode()
            .expect("61 values and short strings encode");
        if let Err(e) = socket.send_to(&bytes, to) {
            eprintln!("error: sending to {to}: {e}");
            return ExitCode::FAILURE;
        }
        sent += 1;
        let next = Duration::from_secs_f64(sent as f64 * dt);
        if let Some(wait) = next.checked_sub(start.elapsed()) {
            std::thread::sleep(wait);
        }
    }
    println!("sent {sent} packets to {to}");
    ExitCode::SUCCESS
}
