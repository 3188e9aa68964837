"""Devices: the hand.  Simulated participants, mouse and network bridge share one interface."""

from motorlab.devices.base import Device, HandState, TrialInfo

__all__ = ["Device", "HandState", "TrialInfo"]
