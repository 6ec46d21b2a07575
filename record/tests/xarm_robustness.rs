//! The protocol parsers take any bytes a socket may deliver: random and mutated input ends in a
//! value or an error, never a panic, and never claims more bytes than it was given.

use fowm_record::xarm::report::{split_report, NormalReport, RealReport, RichReport};
use fowm_record::xarm::{gripper, Command, FirmwareVersion, Request, Response};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

fn exercise(buf: &[u8]) {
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

#[test]
fn random_bytes_never_panic() {
    let mut rng = StdRng::seed_from_u64(1);
    for _ in 0..20_000 {
        let n = rng.random_range(0..700);
        let buf: Vec<u8> = (0..n).map(|_| rng.random()).collect();
        exercise(&buf);
    }
}

#[test]
fn mutated_valid_frames_never_panic() {
    let mut rng = StdRng::seed_from_u64(2);
    let seeds = [
        Request {
            tid: 9,
            protocol: 3,
            register: 21,
            params: vec![0; 43],
        }
        .encode(),
        Response {
            tid: 9,
            protocol: 3,
            register: 1,
            status: Default::default(),
            payload: b"7,7,XI1303,AC1303,v2.6.0".to_vec(),
        }
        .encode(),
        RichReport::default().encode(),
        RealReport::default().encode(),
    ];
    for _ in 0..20_000 {
        let mut buf = seeds[rng.random_range(0..seeds.len())].clone();
        for _ in 0..rng.random_range(1..6) {
            match rng.random_range(0..3) {
                0 if !buf.is_empty() => {
                    let i = rng.random_range(0..buf.len());
                    buf[i] = rng.random();
                }
                1 => buf.truncate(rng.random_range(0..=buf.len())),
                _ => buf.extend((0..rng.random_range(0..50)).map(|_| rng.random::<u8>())),
            }
        }
        exercise(&buf);
    }
}
