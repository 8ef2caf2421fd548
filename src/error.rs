//! Reporting errors: the plugin's errors chain their causes
//! (`std::error::Error::source`) instead of repeating them in their
//! messages, so a log line or a test prints the whole chain with
//! [`report`].

use std::error::Error;

/// `error` and every cause under it, joined by `": "` (each message once).
pub fn report(error: &(dyn Error + 'static)) -> String {
    let mut out = error.to_string();
    let mut cause = error.source();
    while let Some(c) = cause {
        out.push_str(": ");
        out.push_str(&c.to_string());
        cause = c.source();
    }
    out
}
