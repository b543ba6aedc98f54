"""Specific, user-facing errors of the bag tools (each names the bag and the problem)."""
from __future__ import annotations


class BagError(Exception):
    """Base class: something is wrong with a bag or with how it is used."""


class BagNotFoundError(BagError, FileNotFoundError):
    """The path is neither a rosbag2 directory nor an .mcap file."""


class BagCorruptError(BagError):
    """The bag cannot be read: truncated, bad chunk/CRC, undecodable message."""


class BagTopicMissingError(BagError):
    """A topic the operation needs is absent from the bag (or has no messages)."""


class BagTypeError(BagError):
    """A topic is present with an unexpected message type."""


class BagMetadataError(BagError):
    """The metadata note is malformed or inconsistent with what the bag holds."""


class BagExistsError(BagError):
    """Refusing to overwrite an existing bag without --update."""
