"""carfuse.noise: sensor error models from stationary logs, SPEC §6, (32)-(35), (43), (45).

* :mod:`carfuse.noise.models` -- the inverse shaping filter (32) and the other
  candidate models, maximum-likelihood fits, continuous-time model (33), Q/R.
* :mod:`carfuse.noise.diagnostics` -- whiteness tests, ADF/KPSS unit-root tests,
  non-stationarity checks.
* :mod:`carfuse.noise.allan` -- overlapping Allan deviation, IEEE 952 terms, analytic
  Allan variances of the models.
* :mod:`carfuse.noise.analysis` -- the per-channel pipeline and the stage metrics.
* :mod:`carfuse.noise.composite` -- the composite model (white, quantiser, bias
  instability as Gauss-Markov states, random walk, ramp) fitted to the Allan variance.
* :mod:`carfuse.noise.synth` -- synthetic still logs with known IEEE 952 terms.
* the stage figures are in :mod:`carfuse.plots.noise` (matplotlib, imported on demand).
"""

from carfuse.noise.allan import AllanDeviation, allan_deviation, ieee952_terms, predicted_adev
from carfuse.noise.analysis import (
    DEFAULT_CHANNELS,
    NoiseOptions,
    characterise_channel,
    characterise_signals,
    model_from_result,
    noise_metrics,
    whiten,
)
from carfuse.noise.errors import LogTooShortError, NoiseError, NonStationaryError
from carfuse.noise.models import (
    NoiseModel,
    continuous_time,
    fit_ar1,
    inverse_shaping_filter,
    required_samples,
    simulate,
)

__all__ = [
    "DEFAULT_CHANNELS",
    "AllanDeviation",
    "LogTooShortError",
    "NoiseError",
    "NoiseModel",
    "NoiseOptions",
    "NonStationaryError",
    "allan_deviation",
    "characterise_channel",
    "characterise_signals",
    "continuous_time",
    "fit_ar1",
    "ieee952_terms",
    "inverse_shaping_filter",
    "model_from_result",
    "noise_metrics",
    "predicted_adev",
    "required_samples",
    "simulate",
    "whiten",
]
