-- 0002: user accounts and authentication tokens (owner: server helper).
-- Passwords are stored only as argon2id hashes; tokens only as SHA-256 digests, so a copy of
-- the database does not let anyone log in. Times are Unix seconds (REAL).
CREATE TABLE IF NOT EXISTS users (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    username TEXT NOT NULL UNIQUE COLLATE NOCASE,
    password_hash TEXT NOT NULL,
    role TEXT NOT NULL CHECK (role IN ('clinician', 'admin')),
    display_name TEXT NOT NULL DEFAULT '',
    active INTEGER NOT NULL DEFAULT 1,
    created_at REAL NOT NULL
);

CREATE TABLE IF NOT EXISTS auth_tokens (
    token_sha256 TEXT PRIMARY KEY,
    user_id INTEGER NOT NULL REFERENCES users(id) ON DELETE CASCADE,
    kind TEXT NOT NULL CHECK (kind IN ('cookie', 'bearer')),
    created_at REAL NOT NULL,
    expires_at_s REAL NOT NULL
);

CREATE INDEX IF NOT EXISTS auth_tokens_user ON auth_tokens (user_id);
