//! A streaming `.npy` writer (format 1.0, C order, little-endian): the header first, then
//! samples appended as they are rendered, so a shard never sits in memory whole.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use half::f16;

/// Element types written by the dataset.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dtype {
    /// float16.
    F16,
    /// float32.
    F32,
    /// uint8.
    U8,
}

impl Dtype {
    fn descr(self) -> &'static str {
        match self {
            Dtype::F16 => "<f2",
            Dtype::F32 => "<f4",
            Dtype::U8 => "|u1",
        }
    }

    fn size(self) -> usize {
        match self {
            Dtype::F16 => 2,
            Dtype::F32 => 4,
            Dtype::U8 => 1,
        }
    }
}

/// The header of an array of `shape`, padded so the data starts at a multiple of 64 bytes.
pub fn header(dtype: Dtype, shape: &[usize]) -> Vec<u8> {
    let dims = match shape.len() {
        1 => format!("({},)", shape[0]),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    let mut dict = format!(
        "{{'descr': '{}', 'fortran_order': False, 'shape': {dims}, }}",
        dtype.descr()
    );
    let unpadded = 10 + dict.len() + 1;
    dict.push_str(&" ".repeat(unpadded.next_multiple_of(64) - unpadded));
    dict.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out
}

/// An open `.npy` file being filled in order.
pub struct NpyWriter {
    path: PathBuf,
    out: BufWriter<File>,
    dtype: Dtype,
    expected: usize,
    written: usize,
}

impl NpyWriter {
    /// Creates `path` for an array of `dtype` and `shape`.
    pub fn create(path: &Path, dtype: Dtype, shape: &[usize]) -> std::io::Result<NpyWriter> {
        let mut out = BufWriter::with_capacity(1 << 20, File::create(path)?);
        out.write_all(&header(dtype, shape))?;
        Ok(NpyWriter {
            path: path.to_path_buf(),
            out,
            dtype,
            expected: shape.iter().product(),
            written: 0,
        })
    }

    fn check(&mut self, dtype: Dtype, n: usize) {
        assert_eq!(dtype, self.dtype, "{}: element type", self.path.display());
        self.written += n;
        assert!(
            self.written <= self.expected,
            "{}: more elements than the shape holds",
            self.path.display()
        );
    }

    /// Appends float16 values.
    pub fn f16(&mut self, values: &[f16]) -> std::io::Result<()> {
        self.check(Dtype::F16, values.len());
        let mut buf = Vec::with_capacity(values.len() * 2);
        for v in values {
            buf.extend_from_slice(&v.to_le_bytes());
        }
        self.out.write_all(&buf)
    }

    /// Appends float32 values.
    pub fn f32(&mut self, values: &[f32]) -> std::io::Result<()> {
        self.check(Dtype::F32, values.len());
        let mut buf = Vec::with_capacity(values.len() * 4);
        for v in values {
            buf.extend_from_slice(&v.to_le_bytes());
        }
        self.out.write_all(&buf)
    }

    /// Appends bytes.
    pub fn u8(&mut self, values: &[u8]) -> std::io::Result<()> {
        self.check(Dtype::U8, values.len());
        self.out.write_all(values)
    }

    /// Flushes and checks that exactly the shape's elements were written.
    pub fn finish(mut self) -> std::io::Result<()> {
        if self.written != self.expected {
            return Err(std::io::Error::other(format!(
                "{}: {} of {} elements written",
                self.path.display(),
                self.written,
                self.expected
            )));
        }
        self.out.flush()?;
        self.out.get_ref().sync_all()?;
        let _ = self.dtype.size();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_is_aligned_and_readable() {
        let h = header(Dtype::F16, &[2, 32, 3, 32, 32]);
        assert_eq!(h.len() % 64, 0);
        let text = std::str::from_utf8(&h[10..]).unwrap();
        assert!(text.starts_with(
            "{'descr': '<f2', 'fortran_order': False, 'shape': (2, 32, 3, 32, 32), }"
        ));
        assert!(text.ends_with('\n'));
        assert_eq!(u16::from_le_bytes([h[8], h[9]]) as usize, h.len() - 10);
        assert!(
            std::str::from_utf8(&header(Dtype::U8, &[5])[10..])
                .unwrap()
                .contains("(5,)")
        );
    }

    #[test]
    fn counts_are_enforced() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = NpyWriter::create(&dir.path().join("a.npy"), Dtype::F32, &[2, 2]).unwrap();
        w.f32(&[1.0, 2.0, 3.0]).unwrap();
        assert!(w.finish().is_err());
        let mut w = NpyWriter::create(&dir.path().join("b.npy"), Dtype::U8, &[3]).unwrap();
        w.u8(&[1, 2, 3]).unwrap();
        w.finish().unwrap();
        let bytes = std::fs::read(dir.path().join("b.npy")).unwrap();
        assert_eq!(&bytes[bytes.len() - 3..], &[1, 2, 3]);
    }
}
