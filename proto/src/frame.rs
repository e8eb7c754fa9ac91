//! Framing: `0x00, COBS(postcard(msg) ++ CRC-32C(postcard(msg)) as little-endian), 0x00`.
//!
//! The leading zero lets a receiver that picked up garbage (a half frame after a reset,
//! line noise) resynchronise at the next frame instead of losing it; consecutive frames
//! therefore carry two zeros between them, and the decoder skips empty frames.

use core::fmt;

use serde::{Deserialize, Serialize, de::DeserializeOwned};

/// CRC-32C (Castagnoli, `crc::CRC_32_ISCSI`): catches every 1-3 bit error at our lengths.
pub const CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISCSI);

/// Longest postcard body of any message, bytes (the largest, a hello reply, needs 148).
pub const MAX_BODY: usize = 192;

const MAX_PAYLOAD: usize = MAX_BODY + 4;

/// Longest encoded frame including both zero delimiters, bytes.
pub const MAX_FRAME: usize = cobs::max_encoding_length(MAX_PAYLOAD) + 2;

/// What can go wrong framing or unframing a message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum FrameError {
    /// The message does not fit [`MAX_BODY`] (encoding) or a frame overran the decoder's
    /// buffer before its delimiter (decoding).
    TooLong,
    /// The bytes between two delimiters are not valid COBS.
    Cobs,
    /// The frame is too short to hold a body and a CRC.
    TooShort,
    /// The CRC does not match: the frame was corrupted.
    Crc,
    /// The CRC matched but the body is not a message of the expected type.
    Message,
}

impl fmt::Display for FrameError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            FrameError::TooLong => "frame too long",
            FrameError::Cobs => "invalid COBS framing",
            FrameError::TooShort => "frame too short",
            FrameError::Crc => "CRC mismatch (corrupted frame)",
            FrameError::Message => "frame holds no valid message",
        })
    }
}

impl core::error::Error for FrameError {}

/// Encodes `msg` as one frame into `out` (at least [`MAX_FRAME`] bytes suffice) and returns
/// the frame's bytes.
pub fn encode<'a, T: Serialize>(msg: &T, out: &'a mut [u8]) -> Result<&'a [u8], FrameError> {
    let mut payload = [0u8; MAX_PAYLOAD];
    let n = postcard::to_slice(msg, &mut payload[..MAX_BODY])
        .map_err(|_| FrameError::TooLong)?
        .len();
    let crc = CRC.checksum(&payload[..n]);
    payload[n..n + 4].copy_from_slice(&crc.to_le_bytes());
    let (first, rest) = out.split_first_mut().ok_or(FrameError::TooLong)?;
    *first = 0;
    let k = cobs::try_encode(&payload[..n + 4], rest).map_err(|_| FrameError::TooLong)?;
    *rest.get_mut(k).ok_or(FrameError::TooLong)? = 0;
    Ok(&out[..k + 2])
}

/// Parses a frame body (from [`Decoder::push`]) as a `T`; trailing bytes are an error.
pub fn parse<'a, T: Deserialize<'a>>(body: &'a [u8]) -> Result<T, FrameError> {
    match postcard::take_from_bytes::<T>(body) {
        Ok((msg, [])) => Ok(msg),
        _ => Err(FrameError::Message),
    }
}

/// A resynchronising frame decoder: push bytes as they arrive; each zero byte ends a frame,
/// which comes out as its checked body or an error. After any error the decoder simply
/// starts again at the next delimiter, so garbage costs at most the frame it touches.
///
/// `N` bounds an encoded frame; the default fits every message of this protocol.
#[derive(Debug, Clone)]
pub struct Decoder<const N: usize = MAX_FRAME> {
    buf: [u8; N],
    len: usize,
    overflow: bool,
}

impl<const N: usize> Default for Decoder<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> Decoder<N> {
    /// An empty decoder.
    pub const fn new() -> Self {
        Decoder {
            buf: [0; N],
            len: 0,
            overflow: false,
        }
    }

    /// Forgets a partly received frame.
    pub fn reset(&mut self) {
        self.len = 0;
        self.overflow = false;
    }

    /// Takes one byte; at a delimiter returns the frame's body (CRC checked and removed) or
    /// what was wrong with it. Empty frames (two zeros in a row) return nothing.
    pub fn push(&mut self, byte: u8) -> Option<Result<&[u8], FrameError>> {
        if byte != 0 {
            match self.buf.get_mut(self.len) {
                Some(slot) => {
                    *slot = byte;
                    self.len += 1;
                }
                None => self.overflow = true,
            }
            return None;
        }
        let len = core::mem::take(&mut self.len);
        if core::mem::take(&mut self.overflow) {
            return Some(Err(FrameError::TooLong));
        }
        if len == 0 {
            return None;
        }
        Some(unframe(&mut self.buf[..len]))
    }

    /// [`Decoder::push`], then [`parse`] as a `T`.
    pub fn push_msg<T: DeserializeOwned>(&mut self, byte: u8) -> Option<Result<T, FrameError>> {
        self.push(byte).map(|r| r.and_then(parse::<T>))
    }
}

fn unframe(buf: &mut [u8]) -> Result<&[u8], FrameError> {
    let n = cobs::decode_in_place(buf).map_err(|_| FrameError::Cobs)?;
    if n < 5 {
        return Err(FrameError::TooShort);
    }
    let (body, crc) = buf[..n].split_at(n - 4);
    let crc = u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]);
    if CRC.checksum(body) != crc {
        return Err(FrameError::Crc);
    }
    Ok(body)
}
