//! A cache of cell tables, so that a program converting many maps (or the
//! same map with a changing rotation) builds each table once.

use super::{CellMode, CellTable};
use crate::Result;
use glam::DVec3;
use std::collections::HashMap;
use std::sync::Arc;

/// What a cell table depends on.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
struct Key {
    width: usize,
    height: usize,
    mode: CellMode,
    rotate_bits: u64,
    lights: Vec<[u64; 3]>,
}

/// Cell tables keyed by (map size, light directions, rotation, mode).
#[derive(Default)]
pub struct TableCache {
    tables: HashMap<Key, Arc<CellTable>>,
}

impl TableCache {
    /// An empty cache.
    pub fn new() -> Self {
        Self::default()
    }

    /// The table for these inputs, built on first use.
    pub fn get(
        &mut self,
        directions: &[DVec3],
        width: usize,
        height: usize,
        mode: CellMode,
        rotate_deg: f64,
    ) -> Result<Arc<CellTable>> {
        let key = Key {
            width,
            height,
            mode,
            rotate_bits: rotate_deg.to_bits(),
            lights: directions
                .iter()
                .map(|d| [d.x.to_bits(), d.y.to_bits(), d.z.to_bits()])
                .collect(),
        };
        if let Some(t) = self.tables.get(&key) {
            return Ok(t.clone());
        }
        let t = Arc::new(CellTable::build(
            directions, width, height, mode, rotate_deg,
        )?);
        self.tables.insert(key, t.clone());
        Ok(t)
    }

    /// Number of tables held.
    pub fn len(&self) -> usize {
        self.tables.len()
    }

    /// True when no table is held.
    pub fn is_empty(&self) -> bool {
        self.tables.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builds_once_per_key() {
        let dirs = vec![DVec3::X, DVec3::Y, DVec3::NEG_Z];
        let mut cache = TableCache::new();
        let a = cache.get(&dirs, 32, 16, CellMode::Sphere, 0.0).unwrap();
        let b = cache.get(&dirs, 32, 16, CellMode::Sphere, 0.0).unwrap();
        assert!(Arc::ptr_eq(&a, &b));
        cache.get(&dirs, 32, 16, CellMode::Sphere, 10.0).unwrap();
        cache.get(&dirs, 64, 32, CellMode::Sphere, 0.0).unwrap();
        assert_eq!(cache.len(), 3);
    }
}
