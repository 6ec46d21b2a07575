//! The records of an MCAP file, read with every length checked before it is used. A damaged or
//! hostile file (a flipped byte in a chunk, a length of 2⁶⁴−1, a chunk that claims gigabytes) is
//! a [`Corrupt`] error naming the byte offset and what was wrong, never an allocation of an
//! untrusted size, an abort or a panic.
//!
//! Framing is read here rather than through the `mcap` crate's readers, because those take record
//! lengths from inside a decompressed chunk without a limit. A top-level record may not be longer
//! than the bytes left in the file; a chunk may not claim more than [`MAX_CHUNK_BYTES`]
//! uncompressed, its decompressed length and CRC must match its header, and a record inside it may
//! not be longer than the bytes left in the chunk; inside a record, every string, map and data
//! length must fit what is left of it ([`Fields`]). Only then are record bodies parsed, by
//! `mcap::parse_record`. The layout is described in docs/episode-files.md.

use std::borrow::Cow;
use std::io::Read;

use mcap::records::{ChunkHeader, Record};

/// The most a chunk may hold uncompressed. The recorder closes chunks at 4 MiB (plus the message
/// that crossed it: a raw 1280×720 depth frame is 1.8 MB), so this leaves a wide margin for
/// other writers while keeping what a corrupt header can make us allocate sane.
pub const MAX_CHUNK_BYTES: u64 = 512 << 20;

/// Opcode (1 byte) and length (8 bytes) in front of every record.
const RECORD_HEADER: usize = 9;

/// What was wrong with a file, and where.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("at byte {offset}: {what}")]
pub struct Corrupt {
    /// Byte offset in the file of the record at fault (for a record inside a chunk: of the chunk).
    pub offset: u64,
    /// What is wrong.
    pub what: String,
    /// The file simply ends inside a top-level record, as one cut off by a crash does. Anything
    /// else (a bad CRC, a chunk that does not decompress, a record that does not parse) is damage.
    pub truncated: bool,
}

fn corrupt(offset: u64, what: impl Into<String>) -> Corrupt {
    Corrupt {
        offset,
        what: what.into(),
        truncated: false,
    }
}

/// One record framed in a byte slice: its opcode and body.
struct Framed<'a> {
    opcode: u8,
    body: &'a [u8],
}

/// Reads the record at `at` in `bytes`, checking its length against what remains. `Ok(None)` at
/// the end of `bytes`.
fn frame(bytes: &[u8], at: usize) -> Result<Option<(Framed<'_>, usize)>, String> {
    let left = bytes.len().saturating_sub(at);
    if left == 0 {
        return Ok(None);
    }
    if left < RECORD_HEADER {
        return Err(format!(
            "a record header is cut off ({left} of its {RECORD_HEADER} bytes)"
        ));
    }
    let opcode = bytes[at];
    let len = u64::from_le_bytes(
        bytes[at + 1..at + RECORD_HEADER]
            .try_into()
            .expect("8 bytes"),
    );
    let room = (left - RECORD_HEADER) as u64;
    if len > room {
        return Err(format!(
            "record (opcode 0x{opcode:02x}) claims {len} bytes but only {room} remain"
        ));
    }
    let start = at + RECORD_HEADER;
    let end = start + len as usize;
    Ok(Some((
        Framed {
            opcode,
            body: &bytes[start..end],
        },
        end,
    )))
}

/// Walks a record body field by field, checking every length prefix against the bytes that
/// remain, before `mcap::parse_record` sees it: its parser reserves a string's declared length
/// (up to 4 GiB) before reading it, and slices an attachment's CRC without checking that it
/// follows the header.
struct Fields<'a> {
    body: &'a [u8],
    at: usize,
}

impl Fields<'_> {
    fn left(&self) -> usize {
        self.body.len() - self.at
    }

    fn skip(&mut self, n: usize, what: &str) -> Result<(), String> {
        if n > self.left() {
            return Err(format!(
                "its {what} needs {n} bytes but only {} remain",
                self.left()
            ));
        }
        self.at += n;
        Ok(())
    }

    fn len_prefix(&mut self, width: usize, what: &str) -> Result<usize, String> {
        let start = self.at;
        self.skip(width, what)?;
        let mut b = [0u8; 8];
        b[..width].copy_from_slice(&self.body[start..start + width]);
        let n = u64::from_le_bytes(b);
        if n > self.left() as u64 {
            return Err(format!(
                "its {what} claims {n} bytes but only {} remain",
                self.left()
            ));
        }
        Ok(n as usize)
    }

    /// A u32 length and that many bytes.
    fn string(&mut self, what: &str) -> Result<(), String> {
        let n = self.len_prefix(4, what)?;
        self.skip(n, what)
    }

    /// A u32 byte length and string pairs filling it.
    fn string_map(&mut self, what: &str) -> Result<(), String> {
        let n = self.len_prefix(4, what)?;
        let mut inner = Fields {
            body: &self.body[self.at..self.at + n],
            at: 0,
        };
        while inner.left() > 0 {
            inner.string(what)?;
            inner.string(what)?;
        }
        self.at += n;
        Ok(())
    }

    /// A u32 byte length and fixed-size entries filling it.
    fn sized(&mut self, width: usize, what: &str) -> Result<(), String> {
        let n = self.len_prefix(width, what)?;
        self.skip(n, what)
    }
}

/// Checks the length prefixes of a record body of `opcode`, field by field as the MCAP format lays
/// the record out.
fn fields_fit(opcode: u8, body: &[u8]) -> Result<(), String> {
    use mcap::records::op;
    let mut f = Fields { body, at: 0 };
    match opcode {
        op::HEADER => {
            f.string("profile")?;
            f.string("library")?;
        }
        op::SCHEMA => {
            f.skip(2, "id")?;
            f.string("name")?;
            f.string("encoding")?;
            f.sized(4, "data")?;
        }
        op::CHANNEL => {
            f.skip(4, "ids")?;
            f.string("topic")?;
            f.string("message encoding")?;
            f.string_map("metadata")?;
        }
        op::CHUNK => {
            f.skip(8 + 8 + 8 + 4, "times, size and CRC")?;
            f.string("compression")?;
            f.sized(8, "records")?;
        }
        op::MESSAGE_INDEX => {
            f.skip(2, "channel id")?;
            f.sized(4, "entries")?;
        }
        op::CHUNK_INDEX => {
            f.skip(8 * 4, "times and offsets")?;
            f.sized(4, "message index offsets")?;
            f.skip(8, "message index length")?;
            f.string("compression")?;
            f.skip(16, "sizes")?;
        }
        op::ATTACHMENT => {
            f.skip(16, "times")?;
            f.string("name")?;
            f.string("media type")?;
            f.sized(8, "data")?;
            f.skip(4, "CRC")?;
        }
        op::ATTACHMENT_INDEX => {
            f.skip(8 * 5, "offsets, times and size")?;
            f.string("name")?;
            f.string("media type")?;
        }
        op::STATISTICS => {
            f.skip(8 + 2 + 4 * 4 + 8 + 8, "counts and times")?;
            f.sized(4, "channel message counts")?;
        }
        op::METADATA => {
            f.string("name")?;
            f.string_map("metadata")?;
        }
        op::METADATA_INDEX => {
            f.skip(16, "offset and length")?;
            f.string("name")?;
        }
        _ => {}
    }
    Ok(())
}

fn parse(offset: u64, f: &Framed<'_>) -> Result<Record<'static>, Corrupt> {
    parse_borrowed(offset, f).map(Record::into_owned)
}

fn parse_borrowed<'a>(offset: u64, f: &Framed<'a>) -> Result<Record<'a>, Corrupt> {
    if let Err(why) = fields_fit(f.opcode, f.body) {
        return Err(corrupt(
            offset,
            format!("record (opcode 0x{:02x}) is damaged: {why}", f.opcode),
        ));
    }
    mcap::parse_record(f.opcode, f.body).map_err(|e| {
        corrupt(
            offset,
            format!("record (opcode 0x{:02x}) does not parse: {e}", f.opcode),
        )
    })
}

/// The top-level records of a file (chunks not unpacked), each with its byte offset, up to the
/// footer. Stops after the first error.
pub struct TopLevel<'a> {
    bytes: &'a [u8],
    at: usize,
    done: bool,
}

impl<'a> TopLevel<'a> {
    /// The records of `bytes`, which must start with the MCAP magic (see
    /// [`check_mcap`](crate::episode::check_mcap)).
    pub fn new(bytes: &'a [u8]) -> Self {
        TopLevel {
            bytes,
            at: mcap::MAGIC.len().min(bytes.len()),
            done: false,
        }
    }

    /// Bytes read so far: the end of the last record returned.
    pub fn consumed(&self) -> u64 {
        self.at as u64
    }
}

impl<'a> Iterator for TopLevel<'a> {
    type Item = Result<(u64, Record<'a>), Corrupt>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        let offset = self.at as u64;
        let (f, end) = match frame(self.bytes, self.at) {
            Ok(Some(x)) => x,
            Ok(None) => {
                self.done = true;
                return None;
            }
            Err(what) => {
                self.done = true;
                return Some(Err(Corrupt {
                    truncated: true,
                    ..corrupt(offset, what)
                }));
            }
        };
        match parse_borrowed(offset, &f) {
            Ok(rec) => {
                self.at = end;
                // The end magic follows the footer; whoever needs it checks it.
                if matches!(rec, Record::Footer(_)) {
                    self.done = true;
                }
                Some(Ok((offset, rec)))
            }
            Err(e) => {
                self.done = true;
                Some(Err(e))
            }
        }
    }
}

/// The records inside a chunk found at `offset`: its data decompressed (no more than its header
/// claims, and no more than [`MAX_CHUNK_BYTES`]), checked against its length and CRC, then framed
/// record by record. Returns the records read and, if the chunk is damaged, where reading
/// stopped; a caller that must not keep part of a chunk drops the records when there is an error.
pub fn chunk_records(
    offset: u64,
    header: &ChunkHeader,
    data: &[u8],
) -> (Vec<Record<'static>>, Option<Corrupt>) {
    let raw = match decompress(offset, header, data) {
        Ok(raw) => raw,
        Err(e) => return (Vec::new(), Some(e)),
    };
    let mut out = Vec::new();
    let mut at = 0;
    loop {
        match frame(&raw, at) {
            Ok(Some((f, end))) => match parse(offset, &f) {
                Ok(rec) => {
                    out.push(rec);
                    at = end;
                }
                Err(mut e) => {
                    e.what = format!("inside the chunk, at its byte {at}: {}", e.what);
                    return (out, Some(e));
                }
            },
            Ok(None) => return (out, None),
            Err(what) => {
                return (
                    out,
                    Some(corrupt(
                        offset,
                        format!("inside the chunk, at its byte {at}: {what}"),
                    )),
                )
            }
        }
    }
}

fn decompress<'a>(
    offset: u64,
    header: &ChunkHeader,
    data: &'a [u8],
) -> Result<Cow<'a, [u8]>, Corrupt> {
    let claimed = header.uncompressed_size;
    if claimed > MAX_CHUNK_BYTES {
        return Err(corrupt(
            offset,
            format!(
                "a chunk claims {claimed} bytes uncompressed, more than the {MAX_CHUNK_BYTES} a \
                 chunk may hold"
            ),
        ));
    }
    let raw: Cow<'a, [u8]> = match header.compression.as_str() {
        "" => Cow::Borrowed(data),
        "zstd" => {
            let mut out = Vec::with_capacity(claimed.min(64 << 20) as usize);
            let decoder = zstd::stream::read::Decoder::with_buffer(data)
                .map_err(|e| corrupt(offset, format!("zstd chunk: {e}")))?;
            // One byte more than claimed, to see a chunk that holds more than it says.
            decoder
                .take(claimed + 1)
                .read_to_end(&mut out)
                .map_err(|e| corrupt(offset, format!("zstd chunk does not decompress: {e}")))?;
            Cow::Owned(out)
        }
        other => {
            return Err(corrupt(
                offset,
                format!("chunk compression {other:?} is not supported (fowm reads zstd)"),
            ))
        }
    };
    if raw.len() as u64 != claimed {
        return Err(corrupt(
            offset,
            format!(
                "a chunk holds {} bytes uncompressed{} but its header says {claimed}",
                raw.len().min(claimed as usize + 1),
                if raw.len() as u64 > claimed {
                    " or more"
                } else {
                    ""
                }
            ),
        ));
    }
    if header.uncompressed_crc != 0 {
        let crc = crc32fast::hash(&raw);
        if crc != header.uncompressed_crc {
            return Err(corrupt(
                offset,
                format!(
                    "chunk CRC is {crc:08x}, its header says {:08x}",
                    header.uncompressed_crc
                ),
            ));
        }
    }
    Ok(raw)
}

/// Every record of a file in order, chunks unpacked, finished or not: a cut-off or damaged file
/// ends with an error item where reading stopped. Records of a damaged chunk read before the
/// damage are returned first.
pub struct Records<'a> {
    top: TopLevel<'a>,
    pending: std::vec::IntoIter<Record<'static>>,
    error: Option<Corrupt>,
}

impl<'a> Records<'a> {
    /// The records of `bytes`, which must start with the MCAP magic.
    pub fn new(bytes: &'a [u8]) -> Self {
        Records {
            top: TopLevel::new(bytes),
            pending: Vec::new().into_iter(),
            error: None,
        }
    }
}

impl<'a> Iterator for Records<'a> {
    type Item = Result<Record<'a>, Corrupt>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(r) = self.pending.next() {
                return Some(Ok(r));
            }
            if let Some(e) = self.error.take() {
                return Some(Err(e));
            }
            match self.top.next()? {
                Ok((offset, Record::Chunk { header, data })) => {
                    let (recs, err) = chunk_records(offset, &header, &data);
                    self.pending = recs.into_iter();
                    if let Some(e) = err {
                        self.error = Some(e);
                        // Nothing after a damaged chunk is trusted.
                        self.top.done = true;
                    }
                }
                Ok((_, rec)) => return Some(Ok(rec)),
                Err(e) => return Some(Err(e)),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file_with(records: &[(u8, Vec<u8>)]) -> Vec<u8> {
        let mut b = mcap::MAGIC.to_vec();
        for (op, body) in records {
            b.push(*op);
            b.extend_from_slice(&(body.len() as u64).to_le_bytes());
            b.extend_from_slice(body);
        }
        b
    }

    #[test]
    fn a_length_beyond_the_file_is_named_not_allocated() {
        let mut b = mcap::MAGIC.to_vec();
        b.push(mcap::records::op::METADATA);
        b.extend_from_slice(&u64::MAX.to_le_bytes());
        b.extend_from_slice(&[0; 20]);
        let items: Vec<_> = Records::new(&b).collect();
        assert_eq!(items.len(), 1);
        let e = items[0].as_ref().unwrap_err();
        assert_eq!(e.offset, 8);
        assert!(e
            .what
            .contains("claims 18446744073709551615 bytes but only 20 remain"));
    }

    #[test]
    fn a_short_attachment_is_an_error_not_a_panic() {
        // log_time, create_time, empty name and media type, data_len: no room for the CRC.
        let mut body = vec![0u8; 16];
        body.extend_from_slice(&0u32.to_le_bytes());
        body.extend_from_slice(&0u32.to_le_bytes());
        body.extend_from_slice(&0u64.to_le_bytes());
        let b = file_with(&[(mcap::records::op::ATTACHMENT, body)]);
        let e = Records::new(&b).next().unwrap().unwrap_err();
        assert!(e.what.contains("CRC needs 4 bytes"), "{e}");
    }

    /// The fuzzer's first find: a string length of 2³²−1 in a chunk header, which the `mcap`
    /// parser reserves before reading.
    #[test]
    fn a_string_longer_than_its_record_is_named_before_parsing() {
        let mut body = vec![0u8; 28];
        body.extend_from_slice(&u32::MAX.to_le_bytes());
        body.extend_from_slice(b"zstd");
        let b = file_with(&[(mcap::records::op::CHUNK, body)]);
        let e = Records::new(&b).next().unwrap().unwrap_err();
        assert!(
            e.what
                .contains("compression claims 4294967295 bytes but only 4 remain"),
            "{e}"
        );
        let mut body = Vec::new();
        body.extend_from_slice(&4u32.to_le_bytes());
        body.extend_from_slice(b"meta");
        body.extend_from_slice(&12u32.to_le_bytes()); // map of 12 bytes
        body.extend_from_slice(&1000u32.to_le_bytes()); // a key longer than the map
        body.extend_from_slice(&[0; 8]);
        let b = file_with(&[(mcap::records::op::METADATA, body)]);
        let e = Records::new(&b).next().unwrap().unwrap_err();
        assert!(e.what.contains("metadata claims 1000 bytes"), "{e}");
    }

    #[test]
    fn a_chunk_claiming_too_much_is_refused_before_decompressing() {
        let header = ChunkHeader {
            message_start_time: 0,
            message_end_time: 0,
            uncompressed_size: u64::MAX,
            uncompressed_crc: 0,
            compression: "zstd".into(),
            compressed_size: 0,
        };
        let (recs, err) = chunk_records(100, &header, &[]);
        assert!(recs.is_empty());
        let e = err.unwrap();
        assert_eq!(e.offset, 100);
        assert!(e.what.contains("more than the"), "{e}");
    }

    #[test]
    fn a_chunk_whose_inner_length_overruns_it_is_named() {
        let mut raw = vec![mcap::records::op::MESSAGE];
        raw.extend_from_slice(&7162257373010276409u64.to_le_bytes());
        raw.extend_from_slice(&[1, 2, 3]);
        let header = ChunkHeader {
            message_start_time: 0,
            message_end_time: 0,
            uncompressed_size: raw.len() as u64,
            uncompressed_crc: crc32fast::hash(&raw),
            compression: String::new(),
            compressed_size: raw.len() as u64,
        };
        let (_, err) = chunk_records(8, &header, &raw);
        let e = err.unwrap();
        assert!(e.what.contains("claims 7162257373010276409 bytes"), "{e}");
    }

    #[test]
    fn a_chunk_with_a_wrong_crc_is_named() {
        let raw = vec![0u8; 4];
        let header = ChunkHeader {
            message_start_time: 0,
            message_end_time: 0,
            uncompressed_size: 4,
            uncompressed_crc: 1,
            compression: String::new(),
            compressed_size: 4,
        };
        let (_, err) = chunk_records(8, &header, &raw);
        assert!(err.unwrap().what.contains("CRC"));
    }
}
