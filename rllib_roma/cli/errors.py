"""The one error type of the `rllib` command: printed as one line, exit code 2."""


class CLIError(Exception):
    """Bad input to `rllib`: the message names the bad key or value and what is allowed."""
