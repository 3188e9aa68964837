"""Devices: the hand.  Simulated participants, mouse and network bridge share one interface."""

from motorlab.devices.base import Capabilities, Device, HandState, TrialInfo

__all__ = ["Capabilities", "Device", "HandState", "TrialInfo"]
