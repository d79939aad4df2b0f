"""Physical constants and the time step: each written once, imported everywhere (SQL included,
through `{{ var('...') }}` in dbt_like_sql/)."""

from __future__ import annotations

# the air-side load (DESIGN.md): u = rho * c_p * Q_sup * (T_sup - T_zone)
RHO_AIR = 1.2  # kg/m3
CP_AIR = 1005.0  # J/(kg K)
RHO_CP = RHO_AIR * CP_AIR  # J/(m3 K)

# the clean table's grid: one row every 15 minutes
STEP_MINUTES = 15
STEP_SECONDS = STEP_MINUTES * 60
STEPS_PER_HOUR = 60 // STEP_MINUTES
STEPS_PER_DAY = 24 * STEPS_PER_HOUR
STEP_HOURS = 1.0 / STEPS_PER_HOUR

# the TRV sweep of the consistency report (DESIGN.md): fixed HVAC levels over the horizon, kW
TRV_LEVELS_KW: tuple[float, ...] = (-4.0, -2.0, 0.0, 2.0, 4.0)

# values the SQL models may name as {{ var('name') }}
SQL_VARS: dict[str, float | int] = {
    "rho_air": RHO_AIR,
    "cp_air": CP_AIR,
    "step_seconds": STEP_SECONDS,
    "step_minutes": STEP_MINUTES,
}
