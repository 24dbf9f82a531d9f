"""kneetune application layer: sessions, plants, storage, export, settings, CLI."""
