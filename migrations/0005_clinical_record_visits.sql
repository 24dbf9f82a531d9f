-- 0005: the clinical record of a patient, visits as appointments that group sessions.
-- patients.clinical_json holds the validated clinical record (app.clinical: age, sex,
-- amputation level, etiology, K-level, time since amputation, residual-limb length, socket,
-- suspension, knee and foot components, clinical notes); '{}' when nothing is recorded.
-- A visit is one appointment of one patient: its calendar date (server local time,
-- YYYY-MM-DD), the clinician and the reason. Every session belongs to one visit. Existing
-- sessions are grouped here into one visit per patient and local calendar date, with the
-- clinician who created the first session of that day. Times are Unix seconds (REAL).
ALTER TABLE patients ADD COLUMN clinical_json TEXT NOT NULL DEFAULT '{}';

CREATE TABLE visits (
    id TEXT PRIMARY KEY,
    patient_id TEXT NOT NULL REFERENCES patients(id),
    visit_date TEXT NOT NULL,          -- YYYY-MM-DD, the server's local calendar date
    clinician TEXT NOT NULL,
    reason TEXT NOT NULL DEFAULT '',
    created_by TEXT NOT NULL,
    created_at REAL NOT NULL,
    updated_at REAL NOT NULL
);
CREATE INDEX visits_patient ON visits(patient_id, visit_date);

ALTER TABLE sessions ADD COLUMN visit_id TEXT REFERENCES visits(id);

INSERT INTO visits (id, patient_id, visit_date, clinician, reason, created_by, created_at,
                    updated_at)
SELECT lower(hex(randomblob(16))), patient_id, day,
       (SELECT s2.created_by FROM sessions s2 WHERE s2.patient_id = g.patient_id
          AND date(s2.created_at, 'unixepoch', 'localtime') = g.day
        ORDER BY s2.created_at, s2.id LIMIT 1),
       '', 'migration', first_at, first_at
FROM (SELECT patient_id, date(created_at, 'unixepoch', 'localtime') AS day,
             min(created_at) AS first_at
      FROM sessions GROUP BY patient_id, day) AS g;

UPDATE sessions SET visit_id = (
    SELECT v.id FROM visits v WHERE v.patient_id = sessions.patient_id
      AND v.visit_date = date(sessions.created_at, 'unixepoch', 'localtime'));
CREATE INDEX sessions_visit ON sessions(visit_id);
