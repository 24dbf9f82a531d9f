-- Which process runs a session, so that a second process opening the same database (the
-- demo next to the dashboard) does not mark the other's live sessions interrupted.
ALTER TABLE sessions ADD COLUMN owner_pid INTEGER;
ALTER TABLE sessions ADD COLUMN owner_host TEXT;
