//! How every trocar binary prints an error: the message and its causes, each cause once.
//!
//! Many error types put their source into their own message (`cannot read x: No such file`) and
//! also return it as `source()`; printing the whole chain (`{:#}`) then repeats the OS error.

/// `e` and its causes joined by ": ", leaving out a cause whose text the message already holds.
pub fn error_chain(e: &(dyn std::error::Error + 'static)) -> String {
    let mut out = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        let text = c.to_string();
        if !out.contains(&text) {
            out.push_str(": ");
            out.push_str(&text);
        }
        cause = c.source();
    }
    out
}

#[cfg(test)]
mod tests {
    use super::error_chain;

    #[derive(Debug)]
    struct Wrapping(std::io::Error, bool);
    impl std::fmt::Display for Wrapping {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            if self.1 {
                write!(f, "intrinsics file cam.yaml: cannot read: {}", self.0)
            } else {
                write!(f, "intrinsics file cam.yaml: cannot read")
            }
        }
    }
    impl std::error::Error for Wrapping {
        fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
            Some(&self.0)
        }
    }

    #[test]
    fn a_cause_already_in_the_message_is_printed_once() {
        let io = || std::io::Error::new(std::io::ErrorKind::NotFound, "No such file or directory");
        let once = error_chain(&Wrapping(io(), true));
        assert_eq!(once, "intrinsics file cam.yaml: cannot read: No such file or directory");
        // A cause the message does not hold is appended.
        let appended = error_chain(&Wrapping(io(), false));
        assert_eq!(
            appended,
            "intrinsics file cam.yaml: cannot read: No such file or directory"
        );
    }
}
