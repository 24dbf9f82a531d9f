"""kneetune HTTP/WebSocket edge (FastAPI). The only layer that imports fastapi."""
