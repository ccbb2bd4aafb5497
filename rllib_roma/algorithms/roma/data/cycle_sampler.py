"""One cycle's env steps from the env runners, optionally sampled while the learner learns.

Synchronous (``num_env_runners=0``, or ``sample_while_learning=False``): the driver asks
every env runner for its share of ``env_steps_per_cycle`` and waits, as RLlib's
`synchronous_parallel_sample` does; the learner idles meanwhile.

Overlapped (``sample_while_learning``: None = on whenever there is a remote env runner,
RoMAConfig's default of one): the result of the request
sent last cycle is collected and the next request goes out at once, so the remote env
runners sample cycle k+1 while the learner runs cycle k's updates (on a 2-core machine:
one core each). The weight push at the end of cycle k is queued behind the running
request (Ray runs an actor's calls in order), so cycle k+1's episodes come from weights
one cycle older than in synchronous mode — the staleness APPO/IMPALA accept, bounded
here to exactly one cycle (one request in flight per runner).

While a few-shot budget or a start search runs, sampling is synchronous: which option
a newcomer wore when an episode was played must be exact. Anything in flight is
collected (`drain`) before the roster or the module set changes.

Errors: an exception that escapes a remote runner's ``sample()`` (a module's check of a
bad observation, a connector) stops the run with that runner's message and traceback
(`EnvRunnerSampleError`). RLlib's fault tolerance would log it, take the runner out of
service and restart it, and the cycle would go on without its sample
(`FaultTolerantActorManager.handle_remote_call_result_errors`, ray 2.60): the same error
again after each restart, and a silent gap. What RLlib retries is kept: an env's
``step`` that raises is caught inside the runner, which rebuilds the env
(``num_env_step_failures``), and a runner process that dies is restarted.
"""

from __future__ import annotations

import logging
import time
import traceback
from dataclasses import dataclass

from ray.rllib.execution.rollout_ops import synchronous_parallel_sample
from ray.rllib.utils.metrics import NUM_ENV_STEPS_SAMPLED

logger = logging.getLogger(__name__)


class EnvRunnerSampleError(RuntimeError):
    """A remote env runner's ``sample()`` raised; the message carries its traceback."""


@dataclass
class _SampleFailure:
    """What a runner sends back instead of its sample when ``sample()`` raised."""
    worker_index: int
    error: str
    traceback: str

SAMPLE_TAG = "roma_cycle_sample"


def _sample_with_metrics(runner):
    try:
        return runner.sample(), runner.get_metrics()
    except Exception as error:            # to the driver as a value (see the top)
        return _SampleFailure(runner.worker_index, f"{type(error).__name__}: {error}",
                              traceback.format_exc()), None


def _raise_failures(failures) -> None:
    if failures:
        f = failures[0]
        raise EnvRunnerSampleError(
            f"env runner {f.worker_index} failed while sampling: {f.error}"
            + (f" ({len(failures) - 1} more runner(s) failed too)" if len(failures) > 1
               else "") + f"\n\nthe runner's traceback:\n{f.traceback}")


class CycleSampler:
    """Sends and collects the env runners' sample requests; holds the runner group, not
    the algorithm."""

    def __init__(self, env_runner_group, env_steps_per_cycle: int,
                 sample_timeout_s: float | None):
        self.group = env_runner_group
        self.env_steps_per_cycle = env_steps_per_cycle
        self.sample_timeout_s = sample_timeout_s
        self.in_flight = 0                       # requests sent and not yet collected

    def next_cycle(self, overlap: bool):
        """(episodes, env runner metrics) of one cycle; with ``overlap`` the next cycle's
        request is in flight when this returns."""
        group = self.group
        if group.num_remote_workers() == 0:      # the local runner: its errors raise here
            return synchronous_parallel_sample(
                worker_set=group, max_env_steps=self.env_steps_per_cycle,
                concat=True, sample_timeout_s=self.sample_timeout_s,
                _uses_new_env_runners=True, _return_metrics=True)
        if not overlap:
            if self.in_flight:
                return self.drain()              # the last overlapped cycle's episodes
            return self._synchronous()
        if not self.in_flight:
            self._send()
        result = self.drain()
        self._send()
        return result

    def _synchronous(self):
        """Requests until the cycle's env steps are in, as `synchronous_parallel_sample`
        does (one round, unless ``rollout_fragment_length`` was set smaller)."""
        episodes, metrics, steps = [], [], 0
        while steps < self.env_steps_per_cycle:
            self._send()
            eps, ms = self.drain()
            if not ms:
                logger.warning("no env runner returned a sample (sample_timeout_s=%s, "
                               "healthy runners: %d); going on without one",
                               self.sample_timeout_s, self.group.num_healthy_remote_workers())
                break
            episodes += eps
            metrics += ms
            steps += sum(int(m.get(NUM_ENV_STEPS_SAMPLED, 0)) for m in ms)
        return episodes, metrics

    def _send(self) -> None:
        self.in_flight = self.group.foreach_env_runner_async(
            _sample_with_metrics, tag=SAMPLE_TAG)

    def drain(self):
        """Waits for every request in flight: (episodes, metrics), empty if none."""
        episodes, metrics = [], []
        timeout = self.sample_timeout_s
        deadline = None if timeout is None else time.monotonic() + timeout
        got, failures = 0, []
        # Outstanding requests, not `got < in_flight`: a runner that died answers with an
        # error, which the group logs and drops (its restart is RLlib's).
        while self.group.num_in_flight_async_reqs(tag=SAMPLE_TAG) > 0:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            ready = self.group.fetch_ready_async_reqs(
                tags=SAMPLE_TAG, timeout_seconds=left)
            for _, (eps, m) in ready:
                if isinstance(eps, _SampleFailure):
                    failures.append(eps)
                    continue
                episodes.extend(eps)
                metrics.append(m)
            got += len(ready)
            if not ready and left == 0.0:
                logger.warning("%d of %d env runner sample requests did not return within "
                               "sample_timeout_s=%s; going on without them",
                               self.in_flight - got, self.in_flight, timeout)
                break
        self.in_flight = 0
        _raise_failures(failures)               # after every request is collected
        return episodes, metrics

    def discard(self) -> None:
        """Drops what is in flight (a restored state replaces the run that asked for it)."""
        if self.in_flight:
            self.drain()
