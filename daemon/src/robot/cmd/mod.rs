//! The robot's commands, one file each: parse a line, apply it, and format it (for robot
//! programs and tests).

pub mod capture;
pub mod status;

pub use capture::Capture;
pub use status::Status;

/// A command line from the robot.
#[derive(Clone, Debug, PartialEq)]
pub enum Command {
    /// `CAPTURE ...`.
    Capture(Capture),
    /// `STATUS`.
    Status(Status),
}

/// A line that is not a valid command: answered with `ERR <seq|-> <code> <message>`.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{code}: {message}")]
pub struct ParseError {
    /// The line's sequence number, where it had a readable one.
    pub seq: Option<u32>,
    /// A stable code: `bad-command`, `bad-syntax`, `bad-pose` or `bad-tag`.
    pub code: &'static str,
    /// What is wrong.
    pub message: String,
}

impl ParseError {
    pub(crate) fn new(seq: Option<u32>, code: &'static str, message: impl Into<String>) -> Self {
        ParseError {
            seq,
            code,
            message: message.into(),
        }
    }
}

impl Command {
    /// Parses one line (terminator removed). Command words are case-insensitive; words are
    /// separated by spaces or tabs.
    pub fn parse(line: &str) -> Result<Command, ParseError> {
        let mut words = line.split_ascii_whitespace();
        let verb = words.next().unwrap_or("");
        if verb.eq_ignore_ascii_case("CAPTURE") {
            Capture::parse(words).map(Command::Capture)
        } else if verb.eq_ignore_ascii_case("STATUS") {
            Status::parse(words).map(Command::Status)
        } else {
            Err(ParseError::new(
                None,
                "bad-command",
                format!(
                    "unknown command {:?}; expected CAPTURE or STATUS",
                    verb.chars().take(32).collect::<String>()
                ),
            ))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_commands_are_named() {
        let e = Command::parse("HELLO 1 2").unwrap_err();
        assert_eq!(e.code, "bad-command");
        assert_eq!(e.seq, None);
        assert!(e.message.contains("\"HELLO\""), "{}", e.message);
        assert!(matches!(Command::parse("status"), Ok(Command::Status(_))));
    }
}
