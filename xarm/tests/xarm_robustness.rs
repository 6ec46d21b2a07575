//! The protocol parsers take any bytes a socket may deliver: random and mutated input ends in a
//! value or an error, never a panic, and never claims more bytes than it was given.

use fowm_xarm::report::{RealReport, RichReport};
use fowm_xarm::robustness::exercise_parsers;
use fowm_xarm::{Request, Response};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

#[test]
fn random_bytes_never_panic() {
    let mut rng = StdRng::seed_from_u64(1);
    for _ in 0..20_000 {
        let n = rng.random_range(0..700);
        let buf: Vec<u8> = (0..n).map(|_| rng.random()).collect();
        exercise_parsers(&buf);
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
        exercise_parsers(&buf);
    }
}
