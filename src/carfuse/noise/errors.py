"""Error types of the noise-characterisation stage.

All subclass :class:`ValueError` so callers that only know the built-in type still
catch them; each message names the channel (and the file, when the caller gives one),
the quantity that was checked and what was expected.
"""

from __future__ import annotations

from carfuse.errors import CarfuseError

__all__ = ["LogTooShortError", "NoiseError", "NonStationaryError"]


class NoiseError(CarfuseError):
    """Bad input to, or impossible request of, the noise characterisation."""


class NonStationaryError(NoiseError):
    """A log that should be stationary (sensor at rest) is not.

    Attributes
    ----------
    channel : str
        Signal name, e.g. ``"tachometer"``.
    findings : list of dict
        The failed checks, each with ``test``, ``statistic``, ``p``, ``t_s`` (where,
        seconds since the log's start, or ``None``) and ``description``.
    """

    def __init__(
        self,
        channel: str,
        findings: list[dict],
        source: str | None = None,
        on_nonstationary: str = "raise",
        n_trims: int = 0,
    ):
        self.channel = channel
        self.findings = findings
        self.source = source
        #: What was computed before the refusal (model-free Allan terms), or None.
        self.partial: dict | None = None
        where = f" in {source}" if source else ""
        lines = "; ".join(f["description"] for f in findings)
        if on_nonstationary == "trim":
            advice = (
                f"It was still refused after {n_trims} cut(s) (on_nonstationary='trim'): "
                f"cut the log by hand to a segment where the sensor is undisturbed, or "
                f"raise max_trims."
            )
        else:
            advice = (
                "Cut the log to a segment where the sensor is undisturbed, or set "
                "on_nonstationary='trim'."
            )
        super().__init__(
            f"channel {channel!r}{where} is not stationary beyond what its fitted error "
            f"model explains (a sensor at rest was expected): {lines}. {advice}"
        )


class LogTooShortError(NoiseError):
    """The log is too short for the requested precision.

    Attributes
    ----------
    channel : str
        Signal name.
    n_samples : int
        Samples available.
    n_required : int
        Samples needed (approximately) for the requested precision.
    """

    def __init__(self, channel: str, n_samples: int, n_required: int, what: str, T: float):
        self.channel = channel
        self.n_samples = int(n_samples)
        self.n_required = int(n_required)
        super().__init__(
            f"channel {channel!r}: log too short for {what}: it has {n_samples} samples "
            f"({n_samples * T:.1f} s at T = {T:g} s) but needs about {n_required} samples "
            f"({n_required * T:.1f} s)."
        )
