//! The API's line framing: one JSON-RPC 2.0 object per line, capped in length. The envelope
//! itself (requests, responses, error codes) is `dock_api::rpc`; the wire format is documented
//! with examples in `docs/api.md`.

use bytes::BytesMut;
use tokio_util::codec::{Decoder, LinesCodec, LinesCodecError};

/// One unit read off a client connection.
#[derive(Debug, PartialEq)]
pub enum Frame {
    /// A complete line (without its `\n` or `\r\n`).
    Line(String),
    /// A line longer than the cap; it is skipped up to its newline.
    TooLong,
    /// A line that is not UTF-8; it is skipped.
    NotUtf8,
}

/// Newline-delimited framing with a cap on the line length. Unlike a bare `LinesCodec` an
/// over-long or non-UTF-8 line is a frame, not a stream error, so one bad line costs one error
/// response and nothing else.
#[derive(Debug)]
pub struct LineCodec {
    inner: LinesCodec,
}

impl LineCodec {
    /// Lines of at most `max_length` bytes.
    pub fn new(max_length: usize) -> Self {
        LineCodec {
            inner: LinesCodec::new_with_max_length(max_length),
        }
    }
}

impl Decoder for LineCodec {
    type Item = Frame;
    type Error = std::io::Error;

    fn decode(&mut self, buf: &mut BytesMut) -> Result<Option<Frame>, std::io::Error> {
        lift(self.inner.decode(buf))
    }

    fn decode_eof(&mut self, buf: &mut BytesMut) -> Result<Option<Frame>, std::io::Error> {
        lift(self.inner.decode_eof(buf))
    }
}

fn lift(r: Result<Option<String>, LinesCodecError>) -> Result<Option<Frame>, std::io::Error> {
    match r {
        Ok(line) => Ok(line.map(Frame::Line)),
        Err(LinesCodecError::MaxLineLengthExceeded) => Ok(Some(Frame::TooLong)),
        Err(LinesCodecError::Io(e)) if e.kind() == std::io::ErrorKind::InvalidData => {
            Ok(Some(Frame::NotUtf8))
        }
        Err(LinesCodecError::Io(e)) => Err(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn over_long_line_is_one_frame_then_reading_goes_on() {
        let mut codec = LineCodec::new(8);
        let mut buf = BytesMut::from(&b"0123456789abcdef\nok\n"[..]);
        assert_eq!(codec.decode(&mut buf).unwrap(), Some(Frame::TooLong));
        let mut frames = Vec::new();
        while let Some(f) = codec.decode(&mut buf).unwrap() {
            frames.push(f);
        }
        assert_eq!(frames, vec![Frame::Line("ok".into())]);
    }

    #[test]
    fn invalid_utf8_is_one_frame() {
        let mut codec = LineCodec::new(64);
        let mut buf = BytesMut::from(&b"\xff\xfe\n{}\n"[..]);
        assert_eq!(codec.decode(&mut buf).unwrap(), Some(Frame::NotUtf8));
        assert_eq!(
            codec.decode(&mut buf).unwrap(),
            Some(Frame::Line("{}".into()))
        );
    }
}
