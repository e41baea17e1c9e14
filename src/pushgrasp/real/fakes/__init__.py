"""Fake devices that speak the real protocols (a TCP URCap server, …), for tests and dry runs without
hardware."""
