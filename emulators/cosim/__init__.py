"""Firmware in the loop: an 8051 firmware image run under ucsim (s51) in lockstep with the
VirtualClock, wired to the emulated SRF02, a bare stepper and the robot's link (docs/firmware.md)."""
