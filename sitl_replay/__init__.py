"""Simulated IMUs with Earth rotation, tlog writer and an autopilot emulator for tests."""
