"""Exception types of the identification subpackage."""


class IdentificationError(ValueError):
    """Bad input to an identifier: wrong shapes, too few samples, invalid options.

    A ``ValueError`` subclass, so callers that catch ``ValueError`` keep working.

    Attributes:
        record: Index of the input record the error is about, when the identifier was given
            several (``None``: not one record's).
    """

    record: int | None = None
