"""The controller moved to ``swingfree.control``; this name stays for code written against it."""

from ..control import Command, Controller, ControllerSettings, Measurement

__all__ = ["Command", "Controller", "ControllerSettings", "Measurement"]
