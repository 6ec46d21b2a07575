//! Damaged episode files are named errors, never an abort or a panic. The fixtures in
//! `tests/fixtures/corrupt/` are a real 6-step reach episode with 16 bytes flipped inside a chunk;
//! each of them made the `mcap` crate's reader (what fowm read files with before) allocate a
//! length taken from the garbage (`memory allocation of 8104636694551929452 bytes failed`, exit
//! 134) or panic (`capacity overflow`). `fuzz-string-length.mcap` is the fuzzer's first find: a
//! chunk header whose compression string claims 4 GiB, which the `mcap` parser reserved before
//! reading. They also seed the `episode_reader` fuzz target.

use std::path::Path;

use fowm_record::episode::{reader, records, robustness};
use fowm_testkit::fixtures;
use rand::{Rng, SeedableRng};

#[test]
fn the_intact_fixture_reads_whole() {
    let s = reader::read(&fixtures::folder().join("reach-6-steps.mcap")).unwrap();
    assert!(s.complete, "{:?}", s.stopped);
    assert_eq!(s.stopped, None);
    assert_eq!(s.meta.unwrap().length, 6);
    let actions = s
        .channels
        .iter()
        .find(|c| c.topic == "/robot/action")
        .unwrap();
    assert_eq!(actions.messages, 6);
}

#[test]
fn each_crashing_input_is_an_error_naming_the_offset() {
    for f in fixtures::corrupt() {
        let bytes = std::fs::read(&f).unwrap();
        let last = records(&f, &bytes).unwrap().last().unwrap();
        let e = last.expect_err("reading ends in an error");
        assert!(e.offset >= 8 && (e.offset as usize) < bytes.len(), "{e}");
        assert!(e.to_string().starts_with("at byte "), "{e}");
        let s = reader::read(&f).unwrap();
        assert!(!s.complete);
        assert!(s.stopped.is_some(), "{}", f.display());
        robustness::exercise_readers(&bytes);
    }
}

/// The probe: 16 bytes flipped somewhere inside a chunk, 60 times, then 200 more and
/// every truncation length at a stride. Any abort kills this test's process.
#[test]
fn random_flips_and_truncations_never_abort_or_panic() {
    let good = std::fs::read(fixtures::folder().join("reach-6-steps.mcap")).unwrap();
    // Top-level chunk extents.
    let mut chunks = Vec::new();
    let mut at = 8;
    while at + 9 <= good.len() {
        let op = good[at];
        let len = u64::from_le_bytes(good[at + 1..at + 9].try_into().unwrap()) as usize;
        if op == mcap::records::op::CHUNK {
            chunks.push((at + 9, at + 9 + len));
        }
        if op == mcap::records::op::DATA_END {
            break;
        }
        at += 9 + len;
    }
    assert!(!chunks.is_empty());
    let mut rng = rand::rngs::StdRng::seed_from_u64(19);
    let mut damaged = 0;
    for _ in 0..260 {
        let (s, e) = chunks[rng.random_range(0..chunks.len())];
        // Past the chunk's two timestamps, which nothing can check.
        let pos = rng.random_range(s + 16..e - 16);
        let mut b = good.clone();
        for byte in b.iter_mut().skip(pos).take(16) {
            *byte ^= rng.random_range(1..=255u8);
        }
        robustness::exercise_readers(&b);
        let path = Path::new("flipped.mcap");
        if reader::summarize(path, &b).map_or(true, |s| s.stopped.is_some()) {
            damaged += 1;
        }
    }
    // A flip inside a chunk fails its lengths, its decompression or its CRC: every one is caught.
    assert_eq!(damaged, 260);
    for cut in (0..good.len()).step_by(37) {
        robustness::exercise_readers(&good[..cut]);
    }
}
