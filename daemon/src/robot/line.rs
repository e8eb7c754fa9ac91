//! Bytes to lines: CR, LF or CR LF ends a line, empty lines are skipped, and a line longer
//! than the limit is reported once its end arrives, without ever holding more than the
//! limit in memory.

use tokio::io::{AsyncBufReadExt, AsyncRead, BufReader};

/// One line from the robot.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Line {
    /// A line of text, without its terminator (and not empty).
    Text(String),
    /// A line longer than the limit; its bytes were dropped.
    TooLong,
    /// A line that is not UTF-8.
    NotUtf8,
}

/// Reads [`Line`]s from a byte stream.
#[derive(Debug)]
pub struct LineReader<R> {
    inner: BufReader<R>,
    max: usize,
    buf: Vec<u8>,
    discarding: bool,
}

impl<R: AsyncRead + Unpin> LineReader<R> {
    /// Reads lines of at most `max` bytes from `inner`.
    pub fn new(inner: R, max: usize) -> Self {
        LineReader {
            inner: BufReader::new(inner),
            max,
            buf: Vec::new(),
            discarding: false,
        }
    }

    /// The next line; none at the end of the stream (a last line without terminator is
    /// dropped: the robot went away in the middle of it).
    ///
    /// Cancel safety: bytes already read stay buffered, so this may be used in `select!`.
    pub async fn next(&mut self) -> std::io::Result<Option<Line>> {
        loop {
            let chunk = self.inner.fill_buf().await?;
            if chunk.is_empty() {
                return Ok(None);
            }
            let end = chunk.iter().position(|&b| b == b'\n' || b == b'\r');
            let take = end.unwrap_or(chunk.len());
            if !self.discarding {
                if self.buf.len() + take > self.max {
                    self.discarding = true;
                    self.buf.clear();
                } else {
                    self.buf.extend_from_slice(&chunk[..take]);
                }
            }
            let Some(end) = end else {
                self.inner.consume(take);
                continue;
            };
            self.inner.consume(end + 1);
            if std::mem::take(&mut self.discarding) {
                return Ok(Some(Line::TooLong));
            }
            let bytes = std::mem::take(&mut self.buf);
            if bytes.iter().all(|b| b.is_ascii_whitespace()) {
                continue;
            }
            return Ok(Some(match String::from_utf8(bytes) {
                Ok(s) => Line::Text(s),
                Err(_) => Line::NotUtf8,
            }));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    async fn lines(input: &[u8], max: usize) -> Vec<Line> {
        let mut r = LineReader::new(input, max);
        let mut out = Vec::new();
        while let Some(l) = r.next().await.unwrap() {
            out.push(l);
        }
        out
    }

    fn text(s: &str) -> Line {
        Line::Text(s.into())
    }

    #[tokio::test]
    async fn terminators_empty_lines_and_limits() {
        assert_eq!(
            lines(b"A\r\nB\nC\rD\r\n\r\n  \r\nE", 16).await,
            [text("A"), text("B"), text("C"), text("D")]
        );
        assert_eq!(
            lines(b"0123456789\r\nOK\r\n", 8).await,
            [Line::TooLong, text("OK")]
        );
        assert_eq!(lines(b"01234567\n", 8).await, [text("01234567")]);
        assert_eq!(
            lines(b"\xff\xfe\r\nSTATUS\r\n", 64).await,
            [Line::NotUtf8, text("STATUS")]
        );
    }

    #[tokio::test]
    async fn a_long_line_over_many_reads_is_one_error() {
        let mut input = vec![b'x'; 100_000];
        input.extend_from_slice(b"\r\nSTATUS\r\n");
        assert_eq!(lines(&input, 512).await, [Line::TooLong, text("STATUS")]);
    }
}
