"""Exception types of the identification subpackage."""


class IdentificationError(ValueError):
    """Bad input to an identifier: wrong shapes, too few samples, invalid options.

    A ``ValueError`` subclass, so callers that catch ``ValueError`` keep working.
    """
