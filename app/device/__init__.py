"""Device link: protocol v1 codec, DeviceLinkPlant (client), device emulator, fault proxy.

Specification: docs/device-protocol.md. Import the parts from their modules
(app.device.plant.DeviceLinkPlant, app.device.emulator.DeviceEmulator,
app.device.proxy.FaultProxy); this package init stays light.
"""
