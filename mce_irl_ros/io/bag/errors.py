"""Errors and warnings of the bag package (every error names the file, and the byte offset where known)."""

from __future__ import annotations

from pathlib import Path


class BagError(Exception):
    """Base class of every error this module raises about a bag."""

    def __init__(self, message: str, *, file: str | Path | None = None,
                 offset: int | None = None):
        super().__init__(message)
        self.file = str(file) if file is not None else None
        self.offset = offset


class BagNotFoundError(BagError, FileNotFoundError):
    """The bag directory / file does not exist."""


class BagExistsError(BagError, FileExistsError):
    """Refusing to overwrite an existing bag."""


class BagMetadataError(BagError):
    """metadata.yaml is missing a field, malformed, or describes something unsupported."""


class BagFileMissingError(BagError):
    """metadata.yaml lists a storage file that is not there."""


class BagFormatError(BagError):
    """A file is not a readable MCAP file."""


class BagTruncatedError(BagFormatError):
    """A file ends before its MCAP footer (the writer was killed or the copy is partial)."""

    def __init__(self, message: str, *, file=None, offset=None,
                 last_good_chunk_offset: int | None = None,
                 last_good_chunk_end: int | None = None):
        super().__init__(message, file=file, offset=offset)
        self.last_good_chunk_offset = last_good_chunk_offset
        self.last_good_chunk_end = last_good_chunk_end


class BagCorruptError(BagFormatError):
    """A record is damaged (CRC mismatch, impossible length, undecodable chunk)."""


class UnknownMessageTypeError(BagError):
    """A message type cannot be imported (interface package not built / not sourced)."""


class MessageDefinitionError(BagError):
    """A .msg definition needed for the schema could not be found or parsed."""


class MessageTooLargeError(BagError):
    """A message is larger than the configured ``max_message_size``."""


class BagWarning(UserWarning):
    """Recoverable problem: fell back to scanning, truncated file salvaged, ..."""
