//! `travatar-capture` as a library: the synthetic light stage, so that other
//! crates' tests can make a dataset in-process. The command-line tool
//! (`main.rs`) is built on it.

pub mod synth;
