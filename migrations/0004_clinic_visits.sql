-- 0004: the clinic visit. Session notes the clinician writes and edits (each
-- change is also written to the audit log with the old and new text), and the patient's
-- cadence so that a simulated session walks at it. Times are Unix seconds (REAL).
CREATE TABLE session_notes (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    session_id TEXT NOT NULL REFERENCES sessions(id),
    text TEXT NOT NULL,
    author TEXT NOT NULL,              -- who wrote it first
    edited_by TEXT,                    -- who changed it last (NULL: never edited)
    created_at REAL NOT NULL,
    updated_at REAL NOT NULL
);
CREATE INDEX session_notes_session ON session_notes(session_id);

ALTER TABLE patients ADD COLUMN cadence_steps_per_min REAL;
