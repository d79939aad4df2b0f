"""EnergyPlus as a step function: reset() -> readings, step(inputs) -> readings.

EnergyPlus owns the time loop and calls back into Python each zone timestep, so it runs in
a worker thread whose callbacks block on queues: at the start of a timestep the callback
waits for the next inputs, at the end it hands back the readings. ctypes releases the GIL
while EnergyPlus computes, so the two threads simply take turns.
"""

from __future__ import annotations

import datetime as dt
import queue
import shutil
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

from pipeline.constants import STEPS_PER_HOUR
from pipeline.virtual_site.eplus_api import KIND_RUN_PERIOD_WEATHER, idd_path, load_api
from pipeline.virtual_site.model_file import Building, render_idf
from pipeline.virtual_site.weather import WeatherFile

_READ_TIMEOUT_S = 600.0  # a step takes milliseconds; this only guards against a hung engine

# (variable name, key) read after every zone timestep
_VARIABLES = {
    "zone_temp_c": ("Zone Mean Air Temperature", "Office"),
    "outdoor_temp_c": ("Site Outdoor Air Drybulb Temperature", "Environment"),
    # the roof is horizontal, so its incident solar is the global horizontal irradiance
    "solar_w_m2": ("Surface Outside Face Incident Solar Radiation Rate per Area", "Roof"),
    "hvac_heating_w": ("Zone Ideal Loads Zone Sensible Heating Rate", "AHU-1"),
    "hvac_cooling_w": ("Zone Ideal Loads Zone Sensible Cooling Rate", "AHU-1"),
}
# (component type, control type, key) set before every zone timestep
_ACTUATORS = {
    "supply_mass_flow_kg_s": ("Ideal Loads Air System", "Air Mass Flow Rate", "AHU-1"),
    "supply_temp_c": ("Ideal Loads Air System", "Air Temperature", "AHU-1"),
    "supply_humidity_ratio": ("Ideal Loads Air System", "Air Humidity Ratio", "AHU-1"),
    "people": ("People", "Number of People", "Office People"),
    "occupant_plug_w": ("ElectricEquipment", "Electricity Rate", "Occupant Plug Loads"),
    "heat_lamp_w": ("OtherEquipment", "Power Level", "Heat Lamps"),
}
# latent loads are out of scope: hold the supply humidity ratio below saturation at 10 degC
_SUPPLY_HUMIDITY_RATIO = 0.0075


class EnergyPlusError(RuntimeError):
    """EnergyPlus failed; the message carries the tail of its eplusout.err."""


class SimulationEnded(RuntimeError):
    """step() was called after the last timestep of the run period."""


@dataclass(frozen=True)
class ZoneInputs:
    """What Python sets for the next 15 minutes: the AHU's air side and the internal gains."""

    supply_mass_flow_kg_s: float
    supply_temp_c: float
    people: float = 0.0
    occupant_plug_w: float = 0.0
    heat_lamp_w: float = 0.0


@dataclass(frozen=True)
class ZoneReadings:
    """The zone after `step` completed timesteps (step 0: the state at the start)."""

    step: int
    zone_temp_c: float
    outdoor_temp_c: float
    solar_w_m2: float
    hvac_sensible_w: float  # EnergyPlus's own account of the air-side load, + = heating
    sim_hours: float


@dataclass(frozen=True)
class _Finished:
    code: int


_STOP = object()


class ZoneEngine:
    """One EnergyPlus run of the office model over `days` days from `start`, stepped by hand
    (`building`: size, orientation and design gains; None is the reference office).

    Use as a context manager, or call close(); reset() starts (or restarts) the run.
    """

    def __init__(
        self,
        weather: WeatherFile,
        start: dt.date,
        days: int,
        workdir: Path | None = None,
        warmup_days: tuple[int, int] = (1, 3),
        keep_files: bool = False,
        building: Building | None = None,
    ) -> None:
        self.weather = weather
        self.start = start
        self.days = days
        self.n_steps = days * 24 * STEPS_PER_HOUR
        self.building = building or Building()
        if building is None:  # the reference office, rendered exactly as before
            self._idf = render_idf(start, days, weather.timezone, warmup_days)
        else:
            self._idf = render_idf(start, days, weather.timezone, warmup_days, building=building)
        self._workdir_arg = workdir
        self._keep_files = keep_files or workdir is not None
        self._api = load_api()
        self._workdir: Path | None = None
        self._thread: threading.Thread | None = None
        self._state: int | None = None
        self._actions: queue.Queue[object] = queue.Queue()
        self._readings: queue.Queue[object] = queue.Queue()
        self._callbacks: list[object] = []
        self._var: dict[str, int] = {}
        self._act: dict[str, int] = {}
        self._started = False
        self._stopping = False
        self._step = 0
        self._failure: BaseException | None = None

    # -- public ------------------------------------------------------------------------------
    def reset(self) -> ZoneReadings:
        """Start a fresh run (after warm-up) and return the readings at its first instant."""
        self.close()
        self._workdir = self._workdir_arg or Path(tempfile.mkdtemp(prefix="thermopilot-eplus-"))
        self._workdir.mkdir(parents=True, exist_ok=True)
        idf = self._workdir / "office.idf"
        idf.write_text(self._idf, encoding="utf-8")
        self._actions, self._readings = queue.Queue(), queue.Queue()
        self._var, self._act = {}, {}
        self._started, self._stopping, self._step, self._failure = False, False, 0, None

        api = self._api
        state = api.state_new()
        self._state = state
        api.set_console_output(state, False)
        for name, key in _VARIABLES.values():
            api.request_variable(state, name, key)
        self._callbacks = [
            api.on_begin_zone_timestep(state, self._on_begin),
            api.on_end_zone_timestep(state, self._on_end),
        ]
        argv = [
            "-i",
            str(idd_path()),
            "-w",
            str(self.weather.path),
            "-d",
            str(self._workdir),
            str(idf),
        ]
        self._thread = threading.Thread(
            target=self._run, args=(state, argv), name="energyplus", daemon=True
        )
        self._thread.start()
        return self._next_readings()

    def step(self, inputs: ZoneInputs) -> ZoneReadings:
        """Apply `inputs` for one 15-minute timestep and return the readings at its end."""
        if self._thread is None:
            raise RuntimeError("ZoneEngine.step() before reset()")
        if self._step >= self.n_steps:
            raise SimulationEnded(f"the run has only {self.n_steps} steps")
        self._actions.put(inputs)
        return self._next_readings()

    def close(self) -> None:
        """Stop EnergyPlus if it is still running and free its state."""
        thread, state = self._thread, self._state
        if thread is not None:
            self._stopping = True
            self._actions.put(_STOP)  # wakes a callback blocked on the next inputs
            thread.join(timeout=60)
        # a worker that did not stop in time may still use the state: leak it rather than crash
        if state is not None and (thread is None or not thread.is_alive()):
            self._api.state_delete(state)
        self._thread, self._state, self._callbacks = None, None, []
        if self._workdir is not None and not self._keep_files:
            shutil.rmtree(self._workdir, ignore_errors=True)
        self._workdir = None

    def __enter__(self) -> ZoneEngine:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # -- worker thread -----------------------------------------------------------------------
    def _run(self, state: int, argv: list[str]) -> None:
        try:
            code = self._api.run(state, argv)
        except BaseException as e:  # noqa: BLE001 - reported to the stepping thread
            self._failure, code = e, -1
        self._readings.put(_Finished(code))

    def _in_run_period(self, state: int) -> bool:
        api = self._api
        return (
            api.data_ready(state)
            and not api.warmup(state)
            and api.kind_of_sim(state) == KIND_RUN_PERIOD_WEATHER
        )

    def _on_begin(self, state: int) -> None:
        try:
            if self._stopping or not self._in_run_period(state):
                return
            if not self._started:
                self._bind_handles(state)
                self._started = True
                self._readings.put(self._read(state))
            command = self._actions.get()
            if command is _STOP:
                self._stopping = True
                self._api.stop(state)
                return
            assert isinstance(command, ZoneInputs)
            self._apply(state, command)
        except BaseException as e:  # noqa: BLE001 - ctypes would swallow it
            self._fail(state, e)

    def _on_end(self, state: int) -> None:
        try:
            if self._stopping or not self._started or not self._in_run_period(state):
                return
            self._step += 1
            self._readings.put(self._read(state))
        except BaseException as e:  # noqa: BLE001
            self._fail(state, e)

    def _fail(self, state: int, e: BaseException) -> None:
        self._failure = e
        self._stopping = True
        self._api.stop(state)

    def _bind_handles(self, state: int) -> None:
        api = self._api
        self._var = {k: api.variable_handle(state, *v) for k, v in _VARIABLES.items()}
        self._act = {k: api.actuator_handle(state, *v) for k, v in _ACTUATORS.items()}
        missing = [f"variable {_VARIABLES[k]}" for k, h in self._var.items() if h < 0]
        missing += [f"actuator {_ACTUATORS[k]}" for k, h in self._act.items() if h < 0]
        if missing:
            raise EnergyPlusError("the office model lacks " + "; ".join(missing))

    def _apply(self, state: int, inputs: ZoneInputs) -> None:
        api, act = self._api, self._act
        api.set_actuator(state, act["supply_mass_flow_kg_s"], max(inputs.supply_mass_flow_kg_s, 0))
        api.set_actuator(state, act["supply_temp_c"], inputs.supply_temp_c)
        api.set_actuator(state, act["supply_humidity_ratio"], _SUPPLY_HUMIDITY_RATIO)
        api.set_actuator(state, act["people"], max(inputs.people, 0.0))
        api.set_actuator(state, act["occupant_plug_w"], max(inputs.occupant_plug_w, 0.0))
        api.set_actuator(state, act["heat_lamp_w"], max(inputs.heat_lamp_w, 0.0))

    def _read(self, state: int) -> ZoneReadings:
        api, var = self._api, self._var
        value = {k: api.variable_value(state, h) for k, h in var.items()}
        return ZoneReadings(
            step=self._step,
            zone_temp_c=value["zone_temp_c"],
            outdoor_temp_c=value["outdoor_temp_c"],
            solar_w_m2=value["solar_w_m2"],
            hvac_sensible_w=value["hvac_heating_w"] - value["hvac_cooling_w"],
            sim_hours=api.sim_time_hours(state),
        )

    # -- stepping thread ---------------------------------------------------------------------
    def _next_readings(self) -> ZoneReadings:
        try:
            item = self._readings.get(timeout=_READ_TIMEOUT_S)
        except queue.Empty as e:
            raise EnergyPlusError(f"EnergyPlus gave no readings in {_READ_TIMEOUT_S:.0f} s") from e
        if isinstance(item, ZoneReadings):
            return item
        assert isinstance(item, _Finished)
        if self._failure is not None or item.code != 0:
            cause = f": {self._failure}" if self._failure is not None else ""
            raise EnergyPlusError(
                f"EnergyPlus stopped with exit code {item.code}{cause}\n{self.error_tail()}"
            ) from self._failure
        raise SimulationEnded(f"the run ended after {self._step} of {self.n_steps} steps")

    def error_tail(self, lines: int = 30) -> str:
        """The last lines of eplusout.err (EnergyPlus's own account of what went wrong)."""
        if self._workdir is None:
            return "(no EnergyPlus output folder)"
        err = self._workdir / "eplusout.err"
        if not err.exists():
            return f"(EnergyPlus wrote no {err.name})"
        tail = err.read_text(encoding="utf-8", errors="replace").splitlines()[-lines:]
        return f"tail of {err}:\n" + "\n".join(tail)
