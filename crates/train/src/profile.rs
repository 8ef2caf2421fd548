//! Where a training step's time goes, for `travatar-train bench`.
//!
//! Off by default, and then free: [`timed`] just runs its closure. While a
//! [`Recording`] is alive, every [`timed`] phase first waits for the device
//! to finish the work queued before it, and again after it, so that a GPU's
//! asynchronous work is charged to the phase that queued it; the seconds add
//! up per phase name. Phases may nest (the march's backward runs inside the
//! whole backward pass); the bench reports the outer phase less the inner.

use std::collections::BTreeMap;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use burn::prelude::*;

static ON: AtomicBool = AtomicBool::new(false);
static TIMES: Mutex<BTreeMap<&'static str, f64>> = Mutex::new(BTreeMap::new());

/// Seconds per phase, while recording.
#[derive(Debug)]
pub struct Recording(());

impl Recording {
    /// Starts recording (from zero).
    pub fn start() -> Recording {
        TIMES.lock().unwrap().clear();
        ON.store(true, Ordering::SeqCst);
        Recording(())
    }

    /// The seconds recorded so far per phase.
    pub fn seconds(&self) -> BTreeMap<&'static str, f64> {
        TIMES.lock().unwrap().clone()
    }

    /// Forgets what was recorded (e.g. after untimed warm-up steps).
    pub fn reset(&self) {
        TIMES.lock().unwrap().clear();
    }
}

impl Drop for Recording {
    fn drop(&mut self) {
        ON.store(false, Ordering::SeqCst);
    }
}

/// True while a [`Recording`] is alive.
pub fn recording() -> bool {
    ON.load(Ordering::Relaxed)
}

/// Runs `f` as phase `name` (see the module docs); `sync` waits for the
/// device's queued work.
pub fn timed_with<T>(name: &'static str, sync: impl Fn(), f: impl FnOnce() -> T) -> T {
    if !recording() {
        return f();
    }
    sync();
    let t0 = Instant::now();
    let r = f();
    sync();
    *TIMES.lock().unwrap().entry(name).or_insert(0.0) += t0.elapsed().as_secs_f64();
    r
}

/// [`timed_with`] on `device`.
pub fn timed<T>(name: &'static str, device: &Device, f: impl FnOnce() -> T) -> T {
    timed_with(
        name,
        || {
            let _ = device.sync();
        },
        f,
    )
}
