//! The held-out split of a run's offline data: the episodes a run never trains on, so that its
//! model report measures the reward head, values, dynamics and uncertainty on data the model has
//! not seen. An episode is held out when the hash of its id falls in the configured share
//! (`train.holdout`), so the split is fixed: the same episode is held out by every run at that
//! share, whatever else its selection holds, and a finetuning run never trains on what its
//! parent held out. The catalog records each run's split (`catalog lineage` shows it).

use sha2::{Digest, Sha256};

use fowm_catalog::Holdout;
use fowm_convert::ReplayBuffer;

/// Mixed into every id's hash, so the split does not correlate with other uses of id hashes.
const SALT: &[u8] = b"fowm holdout v1\0";

/// Where the id `id` falls in [0, 1): the first 8 bytes of SHA-256(salt ‖ id) over 2⁶⁴.
pub fn position(id: &str) -> f64 {
    let d = Sha256::new()
        .chain_update(SALT)
        .chain_update(id.as_bytes())
        .finalize();
    let x = u64::from_be_bytes(d[..8].try_into().expect("8 bytes"));
    x as f64 / 2f64.powi(64)
}

/// Whether the episode `id` is held out at `share` (never for a share of 0 or less).
pub fn is_held_out(id: &str, share: f64) -> bool {
    share > 0.0 && position(id) < share
}

/// Moves the held-out episodes of `buffer` at `share` into a buffer of their own and returns it
/// with the split as the catalog records it; `buffer` keeps the episodes to train on.
pub fn split(buffer: &mut ReplayBuffer, share: f64) -> (ReplayBuffer, Holdout) {
    let held = buffer.split_off(|id| is_held_out(id, share));
    let mut episodes: Vec<String> = held.episodes.iter().map(|e| e.id.clone()).collect();
    episodes.sort();
    (held, Holdout { share, episodes })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ids(n: usize) -> Vec<String> {
        (0..n).map(|i| format!("01JEPISODE{i:016}")).collect()
    }

    #[test]
    fn the_split_is_a_function_of_the_id_alone() {
        let all = ids(2000);
        let held: Vec<&String> = all.iter().filter(|i| is_held_out(i, 0.1)).collect();
        // The same ids in another order, or among other episodes, are held out the same way.
        let mut shuffled = all.clone();
        shuffled.reverse();
        let again: Vec<&String> = shuffled.iter().filter(|i| is_held_out(i, 0.1)).collect();
        assert_eq!(held.len(), again.len());
        assert!(again.iter().all(|i| held.contains(i)));
        // About the share asked for: 200 ± 3σ (σ = √(2000·0.1·0.9) ≈ 13.4).
        assert!((160..=240).contains(&held.len()), "{} held out", held.len());
        // A larger share holds out a superset; none and everything at the ends.
        assert!(held.iter().all(|i| is_held_out(i, 0.3)));
        assert!(!all.iter().any(|i| is_held_out(i, 0.0)));
        assert!(all.iter().all(|i| is_held_out(i, 1.0)));
    }

    #[test]
    fn positions_are_fixed_across_builds() {
        // The split of recorded runs must not move: pin one position.
        let p = position("01JEPISODE0000000000000000");
        assert!((0.0..1.0).contains(&p));
        assert_eq!(p, position("01JEPISODE0000000000000000"));
        assert_ne!(p, position("01JEPISODE0000000000000001"));
        assert_eq!(format!("{p:.12}"), PINNED);
    }

    /// SHA-256("fowm holdout v1\0" ‖ "01JEPISODE0000000000000000")'s first 8 bytes over 2⁶⁴,
    /// as Python's hashlib computes it.
    const PINNED: &str = "0.260321123131";
}
