//! Choosing frames of a dataset.

/// `n` frame positions spread evenly over `total` (all when `n >= total`).
pub fn spread(total: usize, n: usize) -> Vec<usize> {
    if n >= total {
        return (0..total).collect();
    }
    let mut v: Vec<usize> = (0..n).map(|i| i * total / n).collect();
    v.dedup();
    v
}
