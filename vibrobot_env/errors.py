"""The exception of a user's input mistake.

:class:`UserInputError` is what the library raises when a value that came from the user is
unusable: a config key, a file that is missing, malformed or holds a wrong value, a bad
command-line option.  Its message names the offending value and where it came from (the
option, file or key).  The ``vibrobot`` command line shows it as one line with exit status 2
(a usage or input error); any other exception is a bug of the program and is shown with its
traceback and exit status 1.

It is a :class:`ValueError`, so ``except ValueError`` (and ``pytest.raises(ValueError)``)
still catches it.  The pattern, for a check of user input::

    from vibrobot_env.errors import UserInputError

    if value < 1:
        raise UserInputError(f"config key 'periods_per_step' = {value!r} must be >= 1")

and, to add where the value came from to an error raised by a lower layer::

    except UserInputError as err:
        raise UserInputError(f"config file {str(path)!r}: {err}") from None
"""

from __future__ import annotations

__all__ = ["UserInputError"]


class UserInputError(ValueError):
    """A value given by the user (an option, a file, a config key) is unusable; the message
    names the value and the option, file or key.  The command line reports it in one line
    with exit status 2."""
