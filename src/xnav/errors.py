"""The one exception type a user's mistake turns into.

Readers and checks raise :class:`XnavError` with a message that names the file, the
field and what to do; the command line prints it on one line and exits with status 2.
"""


class XnavError(Exception):
    """A problem with the user's input (file, option, configuration).

    The message is complete and user-facing: it names the file and the field and says
    what to do. Programming errors are *not* XnavErrors and keep their tracebacks.
    """
