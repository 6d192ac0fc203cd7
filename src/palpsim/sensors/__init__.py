"""Sensor models: ATI force/torque (ft), SD-OCT emulator (oct)."""
