//! Schema versions of the catalog and the steps between them.
//!
//! The version lives in SQLite's `user_version`; `application_id` marks the file as a fowm
//! catalog. Opening an older catalog applies the missing steps in one transaction, so a failure
//! leaves it exactly as it was; a newer one is refused rather than guessed at.

use rusqlite::Connection;

/// `application_id` of a fowm catalog ("FOWM" in ASCII).
pub const APPLICATION_ID: i32 = 0x464F_574D;

/// One step: the version it produces and the SQL that gets there from the one before.
pub struct Step {
    /// Version after the step.
    pub version: u32,
    /// What the step adds, for logs.
    pub summary: &'static str,
    /// The statements.
    pub sql: &'static str,
}

/// Every step from an empty database, in order. Never edit a released step: add a new one.
pub const STEPS: &[Step] = &[
    Step {
        version: 1,
        summary: "episodes, tags and frozen subsets",
        sql: r#"
CREATE TABLE episodes (
    seq           INTEGER PRIMARY KEY,
    id            TEXT NOT NULL UNIQUE,
    task          TEXT NOT NULL,
    source        TEXT NOT NULL,
    variant       TEXT NOT NULL,
    status        TEXT NOT NULL,
    success       INTEGER,
    return        REAL,
    length        INTEGER NOT NULL,
    fps           REAL NOT NULL,
    duration_s    REAL NOT NULL,
    operator      TEXT,
    robot         TEXT,
    started_at    TEXT NOT NULL,
    ended_at      TEXT,
    file          TEXT NOT NULL UNIQUE,
    content_hash  TEXT,
    added_at      TEXT NOT NULL
);
-- The full metadata lives beside the row, not in it: the indexed table stays narrow, so queries
-- that touch thousands of rows read few pages.
CREATE TABLE episode_meta (
    seq        INTEGER PRIMARY KEY REFERENCES episodes (seq) ON DELETE CASCADE,
    meta_json  TEXT NOT NULL
);
-- Covering indexes: grouped statistics read only episodes_group; id lists filtered by task (and
-- source, variant) or by start time come out of an index without touching the table.
CREATE INDEX episodes_group ON episodes (task, source, variant, success, return, duration_s, started_at, id);
CREATE INDEX episodes_started ON episodes (started_at, id);
-- Tags point at the row number, so a tag query reaches each row in one lookup.
CREATE TABLE tags (
    tag  TEXT NOT NULL,
    seq  INTEGER NOT NULL REFERENCES episodes (seq) ON DELETE CASCADE,
    PRIMARY KEY (tag, seq)
) WITHOUT ROWID;
CREATE INDEX tags_seq ON tags (seq);
CREATE TABLE subsets (
    name           TEXT PRIMARY KEY,
    query          TEXT NOT NULL,
    content_hash   TEXT NOT NULL,
    episode_count  INTEGER NOT NULL,
    created_at     TEXT NOT NULL,
    refreshed_at   TEXT
);
CREATE TABLE subset_members (
    subset        TEXT NOT NULL REFERENCES subsets (name) ON DELETE CASCADE,
    position      INTEGER NOT NULL,
    episode_id    TEXT NOT NULL,
    episode_hash  TEXT,
    PRIMARY KEY (subset, position)
) WITHOUT ROWID;
"#,
    },
    Step {
        version: 2,
        summary: "runs, checkpoints, and each episode's link to its run, checkpoint and trial",
        sql: r#"
ALTER TABLE episodes ADD COLUMN run TEXT;
ALTER TABLE episodes ADD COLUMN checkpoint TEXT;
ALTER TABLE episodes ADD COLUMN trial INTEGER;
UPDATE episodes SET
    run = (SELECT json_extract(meta_json, '$.run') FROM episode_meta m WHERE m.seq = episodes.seq),
    checkpoint = (SELECT json_extract(meta_json, '$.checkpoint') FROM episode_meta m WHERE m.seq = episodes.seq),
    trial = (SELECT json_extract(meta_json, '$.trial') FROM episode_meta m WHERE m.seq = episodes.seq);
CREATE INDEX episodes_run ON episodes (run, trial);
CREATE TABLE runs (
    name            TEXT PRIMARY KEY,
    kind            TEXT NOT NULL,
    task            TEXT,
    config          TEXT,
    offline_subset  TEXT,
    subset_hash     TEXT,
    parent_run      TEXT,
    created_at      TEXT NOT NULL,
    notes           TEXT
);
CREATE TABLE checkpoints (
    id            TEXT PRIMARY KEY,
    run           TEXT NOT NULL REFERENCES runs (name),
    step          INTEGER NOT NULL,
    path          TEXT NOT NULL,
    content_hash  TEXT,
    created_at    TEXT NOT NULL,
    UNIQUE (run, step)
);
"#,
    },
    Step {
        version: 3,
        summary: "each run's held-out episodes, kept out of its training for its model report",
        sql: r#"
ALTER TABLE runs ADD COLUMN holdout_share REAL;
CREATE TABLE run_holdout (
    run         TEXT NOT NULL REFERENCES runs (name),
    episode_id  TEXT NOT NULL,
    PRIMARY KEY (run, episode_id)
) WITHOUT ROWID;
"#,
    },
];

/// The schema version this build writes.
pub const CURRENT_VERSION: u32 = STEPS[STEPS.len() - 1].version;

/// Reads `user_version`.
pub fn version(conn: &Connection) -> rusqlite::Result<u32> {
    conn.query_row("PRAGMA user_version", [], |r| r.get::<_, i64>(0))
        .map(|v| v as u32)
}

/// Applies the steps after `from` up to `to` inside the caller's transaction, setting the version
/// and application id as it goes.
pub fn apply(conn: &Connection, from: u32, to: u32) -> Result<(), (u32, rusqlite::Error)> {
    for step in STEPS.iter().filter(|s| s.version > from && s.version <= to) {
        conn.execute_batch(step.sql)
            .and_then(|_| conn.pragma_update(None, "user_version", step.version as i64))
            .map_err(|e| (step.version, e))?;
    }
    conn.pragma_update(None, "application_id", APPLICATION_ID)
        .map_err(|e| (to, e))?;
    Ok(())
}
