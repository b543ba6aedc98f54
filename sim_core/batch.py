"""Batch runs: a scenario in, full time histories out, on the same kernel as live use."""
from __future__ import annotations

from collections.abc import Sequence

from .history import History
from .inputs import InputHistory, drive
from .params import VehicleModel, load_params
from .scenario import Scenario
from .simulator import STEP_S, InitialCondition, Simulator


def initial_condition(scenario: Scenario, params: VehicleModel | None = None) -> InitialCondition:
    """Where the scenario starts: pedal down, engine at its start speed, at rest or rolling
    (``clutch_engaged``: pedal up, the engine turning with the wheels of ``params``)."""
    if scenario.clutch_engaged:
        from .impact import engaged_engine_speed_rpm

        return InitialCondition(
            engine_speed_rpm=engaged_engine_speed_rpm(params if params is not None else load_params(), scenario),
            vehicle_speed_m_s=scenario.vehicle_speed_m_s, gear=scenario.gear, clutch_pedal=0.0,
            throttle=scenario.start_throttle)
    return InitialCondition(
        engine_speed_rpm=scenario.start_engine_speed_rpm,
        vehicle_speed_m_s=scenario.vehicle_speed_m_s,
        gear=scenario.gear,
        clutch_pedal=1.0,
        throttle=scenario.start_throttle,
    )


def simulator_for(scenario: Scenario, params: VehicleModel | None = None, *,
                  step_s: float | None = None, record: bool = True, integrator: str = "rk4",
                  record_channels: str = "all", record_torques: Sequence[str] | None = None) -> Simulator:
    """A Simulator set up at the scenario's start (pedal down, engine held or idling);
    ``record_channels``, ``record_torques``: as the Simulator's ("series": what a sweep reads)."""
    from .impact import with_kerb

    params = with_kerb(params if params is not None else load_params(), scenario)
    return Simulator(
        params, initial_condition(scenario, params),
        governor_speed_rpm=scenario.engine_speed_rpm,
        clamp_ramp_s=scenario.clamp_ramp_s,
        step_s=step_s,
        record_interval_s=scenario.record_interval_s if record else None,
        integrator=integrator,
        record_channels=record_channels,
        record_torques=record_torques,
    )


# Batch runs keep every recorded channel in memory (History); past this the machine
# would swap or die mid-run, so the run is refused up front with the estimate.
HISTORY_LIMIT_BYTES = 2 * 1024**3


def history_bytes(scenario: Scenario, step_s: float = STEP_S) -> int:
    """Memory the recorded histories of a run take (samples x channels x 8 bytes)."""
    from .history import CHANNELS

    every = max(1, int(round(scenario.record_interval_s / step_s))) * step_s
    return int((scenario.duration_s / every + 2) * len(CHANNELS) * 8)


def max_duration_s(record_interval_s: float = 1e-4, step_s: float = STEP_S) -> float:
    from .history import CHANNELS

    every = max(1, int(round(record_interval_s / step_s))) * step_s
    return HISTORY_LIMIT_BYTES / (len(CHANNELS) * 8) * every


def simulate(scenario: Scenario, params: VehicleModel | None = None, *, step_s: float | None = None,
             integrator: str = "rk4") -> History:
    """Run a scenario to its end and return every recorded channel (``integrator`` "rk4", the
    10 us reference, or "fast"; ``step_s`` None = that integrator's default step)."""
    from .simulator import check_step_s

    step_s = check_step_s(step_s, integrator)
    check_run(scenario, step_s)
    sim = simulator_for(scenario, params, step_s=step_s, integrator=integrator)
    drive(sim, scenario.inputs(), scenario.duration_s, output=False)
    return sim.history()


def check_run(scenario: Scenario, step_s: float) -> None:
    """Refuse a run whose history would be too short to read or too big to hold."""
    every = max(1, int(round(scenario.record_interval_s / step_s))) * step_s
    if scenario.duration_s < 10 * every:
        from .params import ParameterError

        raise ParameterError(f"scenario {scenario.name!r}: {scenario.duration_s:g} s is too short to read anything off "
                             f"histories recorded every {every:g} s (at least {10 * every:g} s)")
    need = history_bytes(scenario, step_s)
    if need > HISTORY_LIMIT_BYTES:
        from .params import ParameterError

        raise ParameterError(
            f"scenario {scenario.name!r}: {scenario.duration_s:g} s recorded every {every:g} s "
            f"needs {need / 1024**3:.3g} GiB of history in memory, more than the {HISTORY_LIMIT_BYTES / 1024**3:g} GiB "
            f"limit (at most {max_duration_s(scenario.record_interval_s, step_s):.0f} s at this record interval): "
            f"shorten --duration or raise the scenario's record_interval_s")


def replay(inputs: InputHistory, params: VehicleModel | None = None, *,
           initial: InitialCondition = InitialCondition(),
           governor_speed_rpm: float | None = None, until_s: float | None = None,
           record_interval_s: float = 1e-3, step_s: float = STEP_S) -> History:
    """Batch simulation of a recorded input history (what the live node would answer)."""
    sim = Simulator(params, initial, governor_speed_rpm=governor_speed_rpm,
                    record_interval_s=record_interval_s, step_s=step_s)
    end = until_s if until_s is not None else (float(inputs.time_s[-1]) if len(inputs.time_s) else 0.0)
    drive(sim, inputs, end, output=False)
    return sim.history()
