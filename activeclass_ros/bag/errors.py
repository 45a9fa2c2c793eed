"""The one exception the bag tools raise for bad input (printed as one line by the CLI)."""


class BagError(ValueError):
    """A bag that cannot be used as asked: not MCAP, another format version, a missing topic..."""
