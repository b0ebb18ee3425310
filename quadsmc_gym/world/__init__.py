"""The world around the vehicle: wind fields, aerodynamic loads, payloads, sensors, scenarios."""
