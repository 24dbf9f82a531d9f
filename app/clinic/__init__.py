"""The clinic: what a clinician sees and keeps of a visit, around the tuning loop of
app.session: the clinical record (record), notes, adjustments in clinical terms
(adjust), why the tuner proposes what it proposes (explain), the plain-language
wording (wording), what the knee holds and keeps after a session (knee, deploy) and
visits over time (visits). It imports nothing from app.session (tests/test_layers.py);
the session imports from it (docs/dev/architecture.md "Rooms")."""
