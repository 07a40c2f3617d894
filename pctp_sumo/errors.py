"""The one exception type the CLI turns into a one-line message and a non-zero exit."""


class PctpError(Exception):
    """A user-facing error: bad input, a broken file, a failed external tool.

    The message must name the file or setting at fault and the cause, on one line.
    """
