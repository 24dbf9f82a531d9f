-- 0006: the clinician's target of a session (tuner.target). Each change is one revision: the
-- whole target after the change, who made it, when and why (the patient's own words when the
-- change follows a preference). The latest revision is the session's target; a session
-- without a revision uses the normative target. A new session of a patient starts with the
-- last target of the patient's previous session (revision 1, source "carried"). Every
-- revision is also written to the audit log. Times are Unix seconds (REAL).
CREATE TABLE session_targets (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    session_id TEXT NOT NULL REFERENCES sessions(id),
    revision INTEGER NOT NULL,         -- 1, 2, ... within the session
    target_json TEXT NOT NULL,         -- {phase: {peak_offset_deg, timing_offset_frac, peak_tol_deg, timing_tol_frac}}
    source TEXT NOT NULL,              -- clinician | carried | achievable | default
    author TEXT NOT NULL,              -- who made the change
    reason TEXT NOT NULL,              -- why (clinical reason)
    preference TEXT,                   -- the patient's own words, when the change follows them
    update_index INTEGER NOT NULL,     -- updates completed when set: used from the next update
    created_at REAL NOT NULL,
    UNIQUE (session_id, revision)
);
CREATE INDEX session_targets_session ON session_targets(session_id);
