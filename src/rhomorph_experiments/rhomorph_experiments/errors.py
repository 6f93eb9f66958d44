"""Typed errors of rhomorph_experiments; messages name the offending bag, file, topic or type."""
from __future__ import annotations


class ExperimentsError(Exception):
    """Base of every error raised by this package."""


class TopicSelectionError(ExperimentsError):
    """A topic list or regex given to the recorder is malformed."""


class MessageDefinitionError(ExperimentsError):
    """A message type's definition cannot be found or parsed."""


class BagWriteError(ExperimentsError):
    """The bag cannot be created or written (path exists, closed, bad split settings)."""


class BagRecoveryError(ExperimentsError):
    """A bag directory cannot be reindexed (no MCAP file, unreadable header)."""


class BagReadError(ExperimentsError):
    """A bag cannot be opened or a topic in it cannot be decoded."""


class AnalysisError(ExperimentsError):
    """A bag lacks the data an analysis needs (topic missing, no matching samples)."""


class ScenarioError(ExperimentsError):
    """A scenario run failed (fleet not up, module did not converge before its deadline)."""
