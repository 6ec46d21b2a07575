//! Command frames on port 502 (docs/xarm-protocol.md §2): a 6-byte big-endian header (transaction
//! id, protocol id, length), then the register, then (in replies) the status byte and the payload.
//!
//! The stream functions take whatever bytes have arrived and return `Ok(None)` until a whole frame
//! is there, so one TCP read may hold part of a frame or several frames.

use crate::{ProtocolError, Status};

/// Header bytes before the register.
pub const HEADER_LEN: usize = 6;
/// The largest value of the length field this implementation accepts. The longest legitimate
/// frames (version strings, RS-485 pass-through) are far shorter; anything larger is garbage.
pub const MAX_LENGTH: usize = 1024;

/// Protocol id of the private protocol.
pub const PROTOCOL_PRIVATE: u16 = 2;
/// Protocol id of the private protocol "with heartbeat" (firmware ≥ 1.8.6, after the first request).
pub const PROTOCOL_PRIVATE_HEARTBEAT: u16 = 3;
/// Protocol id of the SDK's optional 1 Hz heartbeat frames, which get no reply.
pub const PROTOCOL_HEARTBEAT: u16 = 1;

/// A request (client → controller).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Request {
    /// Transaction id; the reply echoes it.
    pub tid: u16,
    /// Protocol id (2 or 3; 1 for heartbeats).
    pub protocol: u16,
    /// The command.
    pub register: u8,
    /// Parameters (floats and int32 little-endian, u16 big-endian, per register).
    pub params: Vec<u8>,
}

/// A reply (controller → client), or a feedback frame when `register` is 0xFF.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Response {
    /// Transaction id of the request it answers.
    pub tid: u16,
    /// Protocol id, echoed from the request.
    pub protocol: u16,
    /// The register, echoed from the request.
    pub register: u8,
    /// Status byte.
    pub status: Status,
    /// Payload after the status byte.
    pub payload: Vec<u8>,
}

impl Request {
    /// The frame's bytes.
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(HEADER_LEN + 1 + self.params.len());
        out.extend_from_slice(&self.tid.to_be_bytes());
        out.extend_from_slice(&self.protocol.to_be_bytes());
        out.extend_from_slice(&((1 + self.params.len()) as u16).to_be_bytes());
        out.push(self.register);
        out.extend_from_slice(&self.params);
        out
    }

    /// Reads one request from the front of `buf`: `Ok(None)` if more bytes are needed, else the
    /// request and how many bytes it used. Heartbeat frames (protocol 1) have no register; they
    /// decode with register 0 and their two bytes as params.
    pub fn decode(buf: &[u8]) -> Result<Option<(Self, usize)>, ProtocolError> {
        let Some((tid, protocol, body)) = split(buf, 1, true, "request frame")? else {
            return Ok(None);
        };
        let used = HEADER_LEN + body.len();
        if protocol == PROTOCOL_HEARTBEAT {
            let req = Request {
                tid,
                protocol,
                register: 0,
                params: body.to_vec(),
            };
            return Ok(Some((req, used)));
        }
        Ok(Some((
            Request {
                tid,
                protocol,
                register: body[0],
                params: body[1..].to_vec(),
            },
            used,
        )))
    }
}

impl Response {
    /// The frame's bytes.
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(HEADER_LEN + 2 + self.payload.len());
        out.extend_from_slice(&self.tid.to_be_bytes());
        out.extend_from_slice(&self.protocol.to_be_bytes());
        out.extend_from_slice(&((2 + self.payload.len()) as u16).to_be_bytes());
        out.push(self.register);
        out.push(self.status.0);
        out.extend_from_slice(&self.payload);
        out
    }

    /// Reads one reply from the front of `buf`: `Ok(None)` if more bytes are needed, else the
    /// reply and how many bytes it used.
    pub fn decode(buf: &[u8]) -> Result<Option<(Self, usize)>, ProtocolError> {
        let Some((tid, protocol, body)) = split(buf, 2, false, "reply frame")? else {
            return Ok(None);
        };
        Ok(Some((
            Response {
                tid,
                protocol,
                register: body[0],
                status: Status(body[1]),
                payload: body[2..].to_vec(),
            },
            HEADER_LEN + body.len(),
        )))
    }

    /// True for an unsolicited feedback frame rather than a reply.
    pub fn is_feedback(&self) -> bool {
        self.register == crate::register::FEEDBACK
    }
}

/// A frame's transaction id, protocol id, and the bytes after the header.
type Split<'a> = (u16, u16, &'a [u8]);

/// Splits the header off a frame at the front of `buf` and checks its length field. Heartbeat
/// frames (protocol 1) may be shorter only where `heartbeats` are expected (requests).
fn split<'a>(
    buf: &'a [u8],
    min_length: usize,
    heartbeats: bool,
    what: &'static str,
) -> Result<Option<Split<'a>>, ProtocolError> {
    if buf.len() < HEADER_LEN {
        return Ok(None);
    }
    let tid = u16::from_be_bytes([buf[0], buf[1]]);
    let protocol = u16::from_be_bytes([buf[2], buf[3]]);
    let length = u16::from_be_bytes([buf[4], buf[5]]) as usize;
    if protocol > PROTOCOL_PRIVATE_HEARTBEAT {
        return Err(ProtocolError::UnknownProtocol(protocol));
    }
    let min = if heartbeats && protocol == PROTOCOL_HEARTBEAT {
        0
    } else {
        min_length
    };
    if length < min {
        return Err(ProtocolError::BadLength { what, length, min });
    }
    if length > MAX_LENGTH {
        return Err(ProtocolError::Oversized {
            what,
            length,
            max: MAX_LENGTH,
        });
    }
    if buf.len() < HEADER_LEN + length {
        return Ok(None);
    }
    Ok(Some((tid, protocol, &buf[HEADER_LEN..HEADER_LEN + length])))
}

/// Little-endian f32 values, as command parameters carry them.
pub fn put_f32s(out: &mut Vec<u8>, values: &[f32]) {
    for v in values {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

/// Reads `N` little-endian f32 values at `offset`, naming `what` if the bytes run out.
pub fn get_f32s<const N: usize>(
    buf: &[u8],
    offset: usize,
    what: &'static str,
) -> Result<[f32; N], ProtocolError> {
    let needed = offset + 4 * N;
    if buf.len() < needed {
        return Err(ProtocolError::Truncated {
            what,
            needed,
            got: buf.len(),
        });
    }
    let mut out = [0f32; N];
    for (i, v) in out.iter_mut().enumerate() {
        let at = offset + 4 * i;
        *v = f32::from_le_bytes([buf[at], buf[at + 1], buf[at + 2], buf[at + 3]]);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn get_pose_example_from_the_spec() {
        let req = Request {
            tid: 7,
            protocol: 3,
            register: 41,
            params: vec![],
        };
        assert_eq!(req.encode(), [0x00, 0x07, 0x00, 0x03, 0x00, 0x01, 0x29]);
        let mut reply = vec![0x00, 0x07, 0x00, 0x03, 0x00, 0x1A, 0x29, 0x00];
        let mut pose = Vec::new();
        put_f32s(
            &mut pose,
            &[200.0, 0.0, 150.0, std::f32::consts::PI, 0.0, 0.0],
        );
        reply.extend_from_slice(&pose);
        let (r, used) = Response::decode(&reply).unwrap().unwrap();
        assert_eq!(used, reply.len());
        assert_eq!(
            (r.tid, r.protocol, r.register, r.status),
            (7, 3, 41, Status(0))
        );
        let p: [f32; 6] = get_f32s(&r.payload, 0, "pose").unwrap();
        assert_eq!(p[0], 200.0);
        assert_eq!(p[3], std::f32::consts::PI);
    }

    #[test]
    fn round_trips_and_streams() {
        let a = Request {
            tid: 1,
            protocol: 2,
            register: 11,
            params: vec![8, 1],
        };
        let b = Request {
            tid: 2,
            protocol: 3,
            register: 13,
            params: vec![],
        };
        let mut stream = a.encode();
        stream.extend(b.encode());
        // Every prefix shorter than the first frame asks for more bytes.
        for n in 0..a.encode().len() {
            assert_eq!(Request::decode(&stream[..n]).unwrap(), None, "prefix {n}");
        }
        let (got_a, used) = Request::decode(&stream).unwrap().unwrap();
        assert_eq!(got_a, a);
        let (got_b, used_b) = Request::decode(&stream[used..]).unwrap().unwrap();
        assert_eq!(got_b, b);
        assert_eq!(used + used_b, stream.len());
        let hb = [0, 0, 0, 1, 0, 2, 0, 0];
        let (h, n) = Request::decode(&hb).unwrap().unwrap();
        assert_eq!((h.protocol, n), (PROTOCOL_HEARTBEAT, 8));
    }

    #[test]
    fn malformed_headers_are_errors() {
        assert!(matches!(
            Request::decode(&[0, 1, 0, 9, 0, 1, 13]),
            Err(ProtocolError::UnknownProtocol(9))
        ));
        assert!(matches!(
            Request::decode(&[0, 1, 0, 2, 0, 0]),
            Err(ProtocolError::BadLength { .. })
        ));
        assert!(matches!(
            Response::decode(&[0, 1, 0, 2, 0, 1, 13]),
            Err(ProtocolError::BadLength { min: 2, .. })
        ));
        assert!(matches!(
            Response::decode(&[0, 0, 0, 1, 0, 0]),
            Err(ProtocolError::BadLength { min: 2, .. })
        ));
        assert!(matches!(
            Response::decode(&[0, 1, 0, 2, 0xFF, 0xFF]),
            Err(ProtocolError::Oversized { .. })
        ));
        assert!(matches!(
            get_f32s::<6>(&[0; 23], 0, "pose"),
            Err(ProtocolError::Truncated {
                needed: 24,
                got: 23,
                ..
            })
        ));
    }
}
