//! A bounded least-recently-used cache of decoded images, shared between
//! threads.

use crate::imageio::LinearImage;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

#[derive(Debug, Default)]
struct Inner {
    /// Image and last-use tick, by file.
    map: HashMap<PathBuf, (Arc<LinearImage>, u64)>,
    /// Files by last-use tick (oldest first).
    order: BTreeMap<u64, PathBuf>,
    bytes: usize,
    tick: u64,
}

/// Holds decoded images up to a total size in bytes; the least recently used
/// go first. An image larger than the whole budget is not kept.
#[derive(Debug)]
pub(crate) struct ImageCache {
    capacity: usize,
    inner: Mutex<Inner>,
}

impl ImageCache {
    /// A cache of at most `capacity` bytes of samples.
    pub(crate) fn new(capacity: usize) -> ImageCache {
        ImageCache {
            capacity,
            inner: Mutex::new(Inner::default()),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        // A panic while holding the lock leaves the maps consistent (every
        // update is a few infallible steps), so a poisoned lock is usable.
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The cached image of `path`, marking it as just used.
    pub(crate) fn get(&self, path: &Path) -> Option<Arc<LinearImage>> {
        let mut g = self.lock();
        let inner = &mut *g;
        inner.tick += 1;
        let tick = inner.tick;
        let (image, last) = inner.map.get_mut(path)?;
        inner.order.remove(last);
        *last = tick;
        inner.order.insert(tick, path.to_path_buf());
        Some(image.clone())
    }

    /// Keeps `image` for `path`, dropping the least recently used images
    /// while over budget.
    pub(crate) fn insert(&self, path: &Path, image: Arc<LinearImage>) {
        let size = image.size_bytes();
        if size > self.capacity {
            return;
        }
        let mut g = self.lock();
        let inner = &mut *g;
        inner.tick += 1;
        let tick = inner.tick;
        if let Some((old, last)) = inner.map.remove(path) {
            inner.order.remove(&last);
            inner.bytes -= old.size_bytes();
        }
        while inner.bytes + size > self.capacity {
            let Some((_, oldest)) = inner.order.pop_first() else {
                break;
            };
            if let Some((old, _)) = inner.map.remove(&oldest) {
                inner.bytes -= old.size_bytes();
            }
        }
        inner.bytes += size;
        inner.order.insert(tick, path.to_path_buf());
        inner.map.insert(path.to_path_buf(), (image, tick));
    }

    /// Number of cached images and their total size in bytes.
    pub(crate) fn usage(&self) -> (usize, usize) {
        let g = self.lock();
        (g.map.len(), g.bytes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn evicts_least_recently_used_within_budget() {
        let img = || Arc::new(LinearImage::filled(2, 2, 1, 0.0).unwrap()); // 16 bytes
        let c = ImageCache::new(40);
        c.insert(Path::new("a"), img());
        c.insert(Path::new("b"), img());
        assert!(c.get(Path::new("a")).is_some());
        c.insert(Path::new("c"), img());
        assert_eq!(c.usage(), (2, 32));
        assert!(
            c.get(Path::new("b")).is_none(),
            "b was the least recently used"
        );
        assert!(c.get(Path::new("a")).is_some() && c.get(Path::new("c")).is_some());
        let big = Arc::new(LinearImage::filled(4, 4, 1, 0.0).unwrap());
        c.insert(Path::new("big"), big);
        assert_eq!(c.usage(), (2, 32), "an image over the budget is not kept");
    }
}
