//! Multiface's KRT camera files (read and write).
