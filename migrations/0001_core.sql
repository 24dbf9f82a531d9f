-- kneetune core schema: patients, sessions, impedance updates, samples, gait cycles,
-- policies, events, audit log, background jobs. Released migrations are never edited.
-- JSON columns hold orjson text (floats round-trip exactly). Times are Unix seconds (REAL).

CREATE TABLE patients (
    id TEXT PRIMARY KEY,
    name TEXT NOT NULL,
    preset TEXT,                       -- sim preset the patient maps to (virtual patients)
    body_mass_kg REAL,
    height_m REAL,
    side TEXT,                         -- prosthetic side: left | right
    notes TEXT NOT NULL DEFAULT '',
    data_json TEXT NOT NULL DEFAULT '{}',
    created_at REAL NOT NULL,
    updated_at REAL NOT NULL
);

CREATE TABLE sessions (
    id TEXT PRIMARY KEY,
    patient_id TEXT NOT NULL REFERENCES patients(id),
    mode TEXT NOT NULL,
    state TEXT NOT NULL,               -- created running paused succeeded stopped failed interrupted
    reason TEXT,
    spec_json TEXT NOT NULL,
    update_index INTEGER NOT NULL DEFAULT 0,   -- updates completed so far
    engine_json TEXT,                  -- resumable engine state after the last update
    created_by TEXT NOT NULL DEFAULT 'system',
    created_at REAL NOT NULL,
    updated_at REAL NOT NULL,
    started_at REAL,
    ended_at REAL
);
CREATE INDEX sessions_patient ON sessions(patient_id);

-- One row per impedance update: features, state, action, cost per phase and the parameters
-- applied after it (params_json) - the parameter history.
CREATE TABLE impedance_updates (
    session_id TEXT NOT NULL REFERENCES sessions(id),
    update_index INTEGER NOT NULL,
    phases_json TEXT NOT NULL,
    params_json TEXT NOT NULL,
    proposed_json TEXT,
    created_at REAL NOT NULL,
    PRIMARY KEY (session_id, update_index)
);

-- Transitions (x, u, g, x', u') per phase for offline pre-training. usable = 0 marks a
-- transition whose action was not the policy's (safety reset, clinician override, reject).
CREATE TABLE samples (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    session_id TEXT NOT NULL REFERENCES sessions(id),
    patient_id TEXT NOT NULL,
    mode TEXT NOT NULL,
    phase TEXT NOT NULL,
    update_index INTEGER NOT NULL,     -- the update at which x' was observed
    features TEXT NOT NULL,            -- time | harmonic
    x_json TEXT NOT NULL,
    u_json TEXT NOT NULL,
    g REAL NOT NULL,
    x_next_json TEXT NOT NULL,
    u_next_json TEXT,
    usable INTEGER NOT NULL DEFAULT 1,
    created_at REAL NOT NULL,
    UNIQUE (session_id, phase, update_index)
);
CREATE INDEX samples_select ON samples(patient_id, mode, phase);

CREATE TABLE gait_cycles (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    session_id TEXT NOT NULL REFERENCES sessions(id),
    update_index INTEGER NOT NULL,     -- the update this cycle was walked for
    cycle_index INTEGER NOT NULL,      -- plant's cycle counter
    duration_s REAL NOT NULL,
    flags_json TEXT NOT NULL,
    t_s_json TEXT NOT NULL,
    knee_angle_deg_json TEXT NOT NULL,
    knee_velocity_deg_s_json TEXT NOT NULL,
    load_n_json TEXT NOT NULL,
    phase_json TEXT NOT NULL,
    body_weight_n REAL NOT NULL DEFAULT 0,
    t_end_wall_s REAL NOT NULL
);
CREATE INDEX gait_cycles_session ON gait_cycles(session_id, update_index);

-- kind: online (H of one phase after a policy update in a session) | offline (a pre-trained
-- set: data_json holds every phase's H and the training selection).
CREATE TABLE policies (
    id TEXT PRIMARY KEY,
    kind TEXT NOT NULL,
    session_id TEXT,
    phase TEXT,
    update_index INTEGER,
    iteration INTEGER NOT NULL DEFAULT 0,
    data_json TEXT NOT NULL,
    created_at REAL NOT NULL
);
CREATE INDEX policies_session ON policies(session_id);

CREATE TABLE events (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    session_id TEXT NOT NULL,
    update_index INTEGER NOT NULL,
    kind TEXT NOT NULL,
    phase TEXT,
    actor TEXT NOT NULL,
    message TEXT NOT NULL,
    details_json TEXT NOT NULL DEFAULT '{}',
    created_at REAL NOT NULL
);
CREATE INDEX events_session ON events(session_id);

CREATE TABLE audit (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    ts REAL NOT NULL,
    actor TEXT NOT NULL,
    action TEXT NOT NULL,
    target TEXT NOT NULL,
    session_id TEXT,
    details_json TEXT NOT NULL DEFAULT '{}'
);
CREATE INDEX audit_session ON audit(session_id);

CREATE TABLE jobs (
    id TEXT PRIMARY KEY,
    kind TEXT NOT NULL,
    state TEXT NOT NULL,               -- queued running done failed
    params_json TEXT NOT NULL,
    result_json TEXT,
    error TEXT,
    created_at REAL NOT NULL,
    updated_at REAL NOT NULL
);
