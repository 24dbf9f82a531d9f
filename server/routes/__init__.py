"""REST and WebSocket routes of the dashboard, one module per resource."""
