"""Domain errors of fmtej_vision; every message says what is wrong and what to change."""


class VisionError(ValueError):
    """Base of the vision errors."""


class ImageFormatError(VisionError):
    """An image message whose fields cannot describe a usable frame."""


class FrameRejected(VisionError):
    """
    A frame refused by the detector or the geometry check.

    ``reason`` is a short tag ('missing', 'extra', 'geometry', 'overlap', 'base', 'size') for
    the statistics.
    """

    def __init__(self, message, reason):
        super().__init__(message)
        self.reason = reason


class CalibrationError(VisionError):
    """Reference points or a calibration file that give no usable pixel -> plane mapping."""
