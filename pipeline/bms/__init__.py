"""The controller on the wire: a BACnet/IP client (bacpypes3), the serve loop with its
watchdog rules and decision log, and the virtual BMS that is its test bench.

No Dagster here, and never torch: `serve` runs a bundle with numpy and onnxruntime alone.
Only `virtual_device` imports the simulator (EnergyPlus), as the BMS of the virtual site.
"""
