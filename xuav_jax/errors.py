"""The ground floor's one error type: every error a user can cause and fix subclasses
:class:`UserError`, and every command turns it into ``error: <one line>`` and exit status 2
(:func:`xuav_jax.cli.main`).  Library modules raise their own subclass (``ConfigError``,
``SceneError``, ``CheckpointError``, ``RecordingError``, ``DeviceError``, ``RendererError``) and
never print or exit."""


class UserError(Exception):
    """A bad argument, value or input file a user can fix: one line on stderr, exit status 2."""


class UsageError(UserError):
    """A bad command-line argument or combination of arguments."""
