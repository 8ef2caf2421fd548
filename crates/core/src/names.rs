//! Names that become file or folder names (camera names, segment names, file
//! names in a manifest): the one check every reader and writer applies before
//! such a name is joined to a path.

/// The longest name accepted, in bytes.
pub const MAX_NAME_BYTES: usize = 128;

/// Checks that `name` can be used as one component of a path: not empty, not
/// `.` or `..`, no `/` or `\`, no NUL or other control character, not
/// absolute (no drive prefix such as `C:`) and at most [`MAX_NAME_BYTES`]
/// bytes.
///
/// `what` names the field (e.g. `cameras[3].name`); the message starts with
/// it and quotes the bad name, so a caller only has to prefix the file.
pub fn check_path_component(what: &str, name: &str) -> Result<(), String> {
    let reason = if name.is_empty() {
        Some("it is empty".to_string())
    } else if name == "." || name == ".." {
        Some("it would name a folder above or the folder itself".to_string())
    } else if name.contains('/') || name.contains('\\') {
        Some("it contains a path separator ('/' or '\\')".to_string())
    } else if name.chars().any(char::is_control) {
        Some("it contains a NUL or other control character".to_string())
    } else if name.contains(':') {
        Some("it contains ':' (a drive or stream prefix on Windows)".to_string())
    } else if name.len() > MAX_NAME_BYTES {
        Some(format!(
            "it is {} bytes long (at most {MAX_NAME_BYTES})",
            name.len()
        ))
    } else {
        None
    };
    match reason {
        Some(r) => Err(format!(
            "{what}: {name:?} cannot be used as a file or folder name: {r}"
        )),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ordinary_names_pass() {
        for n in ["400002", "cam_front-left", "E001 neutral", "a.b", ".hidden"] {
            check_path_component("x", n).unwrap();
        }
        check_path_component("x", &"a".repeat(MAX_NAME_BYTES)).unwrap();
    }

    #[test]
    fn names_that_escape_or_break_a_path_are_refused() {
        for n in [
            "",
            ".",
            "..",
            "../../../victim",
            "a/b",
            "/etc",
            "a\\b",
            "C:\\x",
            "C:",
            "a\0b",
            "a\nb",
            "tab\there",
        ] {
            let m = check_path_component("cameras[0].name", n).unwrap_err();
            assert!(m.starts_with("cameras[0].name: "), "{m}");
            assert!(m.contains(&format!("{n:?}")), "{m}");
        }
        let long = "a".repeat(MAX_NAME_BYTES + 1);
        assert!(
            check_path_component("x", &long)
                .unwrap_err()
                .contains("129 bytes")
        );
    }
}
