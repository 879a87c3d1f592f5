"""User-facing errors: bad input that the command line reports without a traceback."""


class UserError(Exception):
  """Bad input (a file, an option, a field). The message names it and says what is wrong.

  The command line prints `doi: error: <message>` and exits with status 2.
  """
