//! One entry point that runs every episode-file reader over arbitrary bytes, shared by the
//! corrupt-file tests and the `cargo fuzz` target (fuzz/), so both exercise the same surface.

use std::path::Path;

use crate::episode::{reader, records, recover};

/// Feeds `bytes` to the record reader, the summary reader and the salvage of a crashed file (into
/// memory). Each returns values or errors; this function panics only if one of them panics (or
/// aborts the process by allocating what a length in the file claims).
pub fn exercise_readers(bytes: &[u8]) {
    let path = Path::new("fuzz.mcap");
    if let Ok(recs) = records(path, bytes) {
        for r in recs {
            if r.is_err() {
                break;
            }
        }
    }
    let _ = reader::summarize(path, bytes);
    if crate::episode::check_mcap(path, bytes).is_ok() {
        let _ = recover::salvage(path, bytes, None, std::io::Cursor::new(Vec::new()));
    }
}
