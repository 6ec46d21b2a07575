//! Fuzzes the episode-file readers: records, summary and crash salvage (`cargo fuzz run
//! episode_reader`, seeded from fuzz/seeds/episode_reader; see DEVELOPERS.md).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    fowm_record::episode::robustness::exercise_readers(data);
});
