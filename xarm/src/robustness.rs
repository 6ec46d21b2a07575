//! One entry point that runs every protocol parser over arbitrary bytes, shared by the randomised
//! robustness test and the `cargo fuzz` target (fuzz/), so both exercise the same surface.

use crate::report::{split_report, NormalReport, RealReport, RichReport};
use crate::{gripper, Command, FirmwareVersion, Request, Response};

/// Feeds `buf` to every parser as a request stream, a reply stream, a report stream, command
/// parameters of each modelled register, and a gripper reply. Parsers return values or errors;
/// this function panics only if one of them panics or claims more bytes than it was given.
pub fn exercise_parsers(buf: &[u8]) {
    if let Ok(Some((req, used))) = Request::decode(buf) {
        assert!(used <= buf.len());
        let _ = Command::decode(req.register, &req.params);
    }
    for register in [11, 12, 19, 21, 23, 30, 124, 127, 128, 254] {
        let _ = Command::decode(register, buf);
    }
    if let Ok(Some((r, used))) = Response::decode(buf) {
        assert!(used <= buf.len());
        let _ = FirmwareVersion::parse(&r.payload);
    }
    if let Ok(Some((frame, used))) = split_report(buf) {
        assert!(used <= buf.len() && frame.len() == used);
        let _ = RealReport::parse(frame);
        let _ = NormalReport::parse(frame);
        let _ = RichReport::parse(frame);
    }
    let _ = RealReport::parse(buf);
    let _ = RichReport::parse(buf);
    if let Ok(words) = gripper::parse_read_reply(buf) {
        let _ = gripper::join_i32(&words);
    }
}
