//! Fuzzes every xArm frame and report parser (`cargo fuzz run xarm_parsers`; see DEVELOPERS.md).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    fowm_xarm::robustness::exercise_parsers(data);
});
