"""Exception hierarchy of jaxhybrid.

Every check on user input happens eagerly, on the host, before anything is traced, and raises
one of these with the offending field named in the message.
"""


class JaxHybridError(Exception):
    """Base class of all errors raised by jaxhybrid."""


class InvalidInputError(JaxHybridError, ValueError):
    """An argument has a bad value, shape or content; the message names the field."""

    def __init__(self, field: str, problem: str):
        self.field = field
        super().__init__(f"{field}: {problem}")


class ModelError(JaxHybridError, ValueError):
    """A robot model cannot be loaded or used (missing file, bad XML, unsupported joint...)."""


class UnknownNameError(ModelError, KeyError):
    """A name (joint, body, site) does not exist in the model; the message lists the valid ones."""

    def __init__(self, kind: str, name: str, valid, where: str | None = None):
        self.kind, self.name, self.valid, self.where = kind, name, tuple(valid), where
        place = f" in {where}" if where else ""
        super().__init__(f"unknown {kind} {name!r}{place}; the model has: {', '.join(self.valid)}")

    def __str__(self):  # KeyError would otherwise quote the whole message
        return self.args[0]


class NonFiniteError(JaxHybridError, FloatingPointError):
    """A computation produced NaN/inf where a finite result is required (the message says where)."""


class JaxHybridWarning(UserWarning):
    """Base class of the warnings jaxhybrid emits (filter them with ``warnings.simplefilter``)."""


class ConvergenceWarning(JaxHybridWarning):
    """An iterative fit (EM) stopped without converging, or ended degenerate (empty components)."""


class ModelWarning(JaxHybridWarning):
    """A model -- a robot model, or a fitted mixture -- is usable, but something in it is probably
    not what its author meant."""


class DataWarning(JaxHybridWarning):
    """The demonstrations and the settings disagree (start posture, durations, tau), or the
    demonstrations themselves look wrong (identical or near-identical demos)."""


class EmptyComponentWarning(ConvergenceWarning, ModelWarning):
    """EM left GMM components with weight ~0 (:attr:`jaxhybrid.primitives.gmm.EMInfo.num_empty` > 0): the
    fitted mixture has fewer effective states than asked for. Both a convergence and a model warning."""


class GoalNotReachedWarning(JaxHybridWarning):
    """An adapted trajectory ends farther from its goal than ``HybridConfig.goal_tolerance``
    (``AdaptResult.reached`` is False); the message names the goal, the error and any joint-limit
    violation."""
