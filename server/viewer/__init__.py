"""The 3D walker view: the viser scene, its body geometry, the guard of its WebSocket
and the pose feed from simulated plants. Importing this package loads nothing heavy:
viser loads with server.viewer.scene, only when the view is on."""
