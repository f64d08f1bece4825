"""Reduced-order thermal model of the supermarket, the Sales air-handling unit and its PI loop.

Sales (agent-controlled) is a two-node network in the spirit of ISO 13790 / ISO 52016-1:

* air node ``T_a`` (room air, capacity ``C_a``) exchanging heat with the
  supply air ``m_sup c_p (T_send - T_a)``, infiltration and windows (outdoor), the mass node
  (``H_ms``), the five other zones (``G_j``), convective internal gains, the window solar gain share
  and the refrigerated display cases (a sensible heat sink);
* mass node ``T_m`` (slab and half of the furnishings; capacity ``C_m``) coupled to
  the air node, the opaque envelope (outdoor), the ground, the radiative gains and solar.

Integration: the physics is sub-stepped (``AHUParams.substeps``, default 5-minute sub-steps); the
air node is updated implicitly (unconditionally stable), the mass node explicitly (its time constant
is ~10^5 s, far above the sub-step). The moisture balance of Sales is updated implicitly as well.

The other five zones are one-node RC models (exact exponential update per 15-minute step) with an
ideal packaged unit holding their own fixed thermostat band (night set-back when closed).

Sales AHU (DOE PSZ-AC with gas furnace): outdoor/return mixing with the minimum outdoor-air fraction
(1.5 L/s m2), DX cooling coil with ``COP(T_out)``, gas heating coil (efficiency 0.78), then the
draw-through constant-speed fan (``V dp / eta``) whose heat (``fan_heat_fraction`` of its power, 1 in the
DOE file: motor in the air stream) warms the supply air by ``dT_fan = f P_fan / (m c_p)`` after the coils;
supply-air limits. A PI loop with clamping anti-windup sets ``T_send`` so that
``T_a`` tracks the setpoint the agent selects. Modes:

==========  ===================================================================================
``HEAT``    winter setpoint: heating coil only (``T_mix <= T_send <= min(50 C, capacity)``)
``COOL``    summer setpoint: DX coil only + integrated economizer (outdoor air when cooler)
``VENT``    only ventilation (winter): fan on, minimum outdoor air, no coil
``VENT_ECO`` only ventilation (summer): fan on, economizer to a 12.8 C mixed-air low limit, no coil
``OFF``     unit stopped: no fan, no outdoor air (infiltration only); ``T_send`` reads zone air
``NIGHT``   building set-back thermostat outside opening hours: heating with the outdoor-air
            damper closed (not an agent action)
==========  ===================================================================================
"""

from __future__ import annotations

import calendar
import datetime as dt
import math

import numpy as np

from .constants import (
    CP_AIR,
    H_FG,
    MAGNUS_A,
    MAGNUS_B,
    MAGNUS_C,
    P_ATM,
    RHO_AIR,
    TARP_H_MIN,
    TARP_STABLE,
    TARP_UNSTABLE,
    TARP_VERTICAL,
)
from .params import SimParams

HEAT, COOL, VENT, VENT_ECO, OFF, NIGHT = 0, 1, 2, 3, 4, 5
MIXED_AIR_LOW_LIMIT = 12.8  # C, DOE reference buildings economizer mixed-air low limit (55 F)
ONE_THIRD = 1.0 / 3.0  # exponent of the TARP natural-convection coefficient in the temperature difference
J_PER_KWH = 3.6e6


def p_sat(t: float) -> float:
    """Saturation vapour pressure over water, Pa (Magnus, Alduchov & Eskridge 1996)."""
    return MAGNUS_A * math.exp(MAGNUS_B * t / (t + MAGNUS_C))


def w_sat(t: float) -> float:
    p = p_sat(t)
    return 0.622 * p / (P_ATM - p)


def humidity_ratio(t: float, rh: float) -> float:
    p = rh / 100.0 * p_sat(t)
    return 0.622 * p / (P_ATM - p)


def relative_humidity(t: float, w: float) -> float:
    p = w * P_ATM / (0.622 + w)
    rh = 100.0 * p / p_sat(t)
    return 0.0 if rh < 0.0 else (100.0 if rh > 100.0 else rh)


def slab_ground_temperature(t_out: np.ndarray, year: int, mean: float, damping: float) -> list[float]:
    """Daily under-slab temperature, C: ``mean + damping * (monthly mean outdoor - annual mean)``, constant
    within each month, as the EnergyPlus backend writes ``Site:GroundTemperature:BuildingSurface``.

    :param t_out: C, outdoor temperature of the year at a fixed step (whole days), shape ``(n_days * k,)``
    :param year: the calendar year of ``t_out`` (month lengths)
    :param mean: C, annual mean under-slab temperature
    :param damping: -, ratio of the slab's monthly swing to the outdoor monthly swing
    """
    n_days = 366 if calendar.isleap(year) else 365
    month = np.array([(dt.date(year, 1, 1) + dt.timedelta(days=d)).month for d in range(n_days)])
    per_day = np.asarray(t_out, dtype=float).reshape(n_days, -1)
    monthly = np.array([per_day[month == m].mean() for m in range(1, 13)])
    return (mean + damping * (monthly[month - 1] - monthly.mean())).tolist()


class SupermarketModel:
    """State and dynamics of the six zones and the Sales AHU. All quantities are Python floats."""

    def __init__(self, params: SimParams, t_ground: float):
        self.p = params
        b, a = params.building, params.ahu
        v = b.sales_area * b.ceiling_height
        self.c_air = b.air_capacity_factor * RHO_AIR * CP_AIR * v
        self.c_mass = b.mass_capacity_per_area * b.sales_area
        self.h_ms = b.h_ms_per_area * b.sales_area  # W/K, air_mass_convection="constant"
        self.tarp = b.air_mass_convection == "tarp"
        # W/K^(4/3): h A = k_ms |T_m - T_a|^(1/3) (TARP, params.BuildingParams.air_mass_convection), at least the
        # EnergyPlus lower limit of the coefficient over the same surfaces
        a_h = b.convection_area_horizontal
        self.k_ms = b.convection_area_vertical * TARP_VERTICAL + a_h * (TARP_UNSTABLE + TARP_STABLE)
        self.h_ms_min = TARP_H_MIN * (b.convection_area_vertical + 2.0 * a_h)
        self.h_op = b.ua_opaque
        self.h_gr = b.ua_ground
        self.h_win = b.window_area * b.window_u
        # W/K, the window's conduction through its inside film: the convective share to the air, the radiative
        # share to the room's surfaces (the mass node)
        self.h_win_air = b.window_convective_fraction * self.h_win
        self.h_win_mass = self.h_win - self.h_win_air
        self.h_inf_off = b.infiltration_ach * v / 3600.0 * RHO_AIR * CP_AIR
        self.h_inf_on = b.infiltration_ach_fan_on * v / 3600.0 * RHO_AIR * CP_AIR
        self.m_inf_off = b.infiltration_ach * v / 3600.0 * RHO_AIR
        self.m_inf_on = b.infiltration_ach_fan_on * v / 3600.0 * RHO_AIR
        self.m_air = RHO_AIR * v * 2.0  # kg, moisture capacity: air + ~1x hygroscopic buffering
        self.t_ground = t_ground  # C, set per day by the env (under-slab T; Kusuda with ground_model='kusuda')
        self.m_sup = a.supply_flow
        self.x_oa_min = min(1.0, a.oa_per_area * b.sales_area * RHO_AIR / a.supply_flow)
        self.fan_w = a.supply_flow / RHO_AIR * a.fan_pressure / a.fan_efficiency
        # K, supply-air temperature rise through the fan (draw-through, after the coils)
        self.dt_fan = a.fan_heat_fraction * self.fan_w / (a.supply_flow * CP_AIR)
        self.ki_dt = 0.0
        self.gains_open = (b.lights + b.plugs) * b.sales_area
        # W, the convective part of the lights and plugs (to the air); the rest is radiant (to the mass)
        self.gains_open_conv = (b.lights * b.lights_convective_fraction + b.plugs * b.plugs_convective_fraction) * (
            b.sales_area
        )
        self.people_sens = b.people_density * b.people_sensible * b.sales_area
        self.people_conv = b.people_convective_fraction
        self.people_lat_kg = b.people_density * b.people_latent * b.sales_area / H_FG
        self.refr = b.refrigeration_sensible * b.sales_area
        self.sol_win = b.window_area * b.window_shgc
        self.sol_roof = b.roof_solar_factor * b.sales_area
        zs = b.zones
        self.z_ua = [z.ua_out for z in zs]
        self.z_g = [z.g_sales for z in zs]
        self.z_c = [z.capacity for z in zs]
        self.z_area = [z.floor_area for z in zs]
        self.z_gain = [(z.gain_peak * z.floor_area, z.gain_closed * z.floor_area) for z in zs]
        self.z_sp = [(z.heat_sp, z.cool_sp, z.heat_sp_closed) for z in zs]
        self.z_cap = [(z.heat_capacity, z.cool_capacity) for z in zs]
        self.z_fan_w = [self.fan_w / b.sales_area * z.floor_area for z in zs]  # same W/m2 as Sales
        self.g_tot = sum(self.z_g)
        self.eff = a.heating_efficiency
        self.cop_consts = (a.cop_rated, a.cop_slope, a.cop_rated_tout, a.cop_min, a.cop_max)
        self.refr_night = self.refr * b.refrigeration_night_factor
        self.sol_air = b.solar_to_air
        self.h_mass_out = self.h_op + self.h_gr + self.h_win_mass
        self.dehum_refr = b.refrigeration_dehum
        self.kp = a.kp
        self.ki_per_s = a.kp / a.ti
        self.ahu_consts = (
            a.heating_capacity,
            a.cooling_capacity,
            a.t_send_min,
            a.t_send_max,
            a.economizer_max_oa,
            a.coil_bypass,
        )
        self._decay = {}
        self.reset_state(20.0, 50.0)

    # ------------------------------------------------------------------ state
    def reset_state(self, t_init: float, rh_init: float, t_zones=None) -> None:
        self.t_a = float(t_init)
        self.t_m = float(t_init)
        self.w = humidity_ratio(t_init, rh_init)
        self.t_z = [float(t_init)] * len(self.z_ua) if t_zones is None else [float(t) for t in t_zones]
        self.integ = 0.0
        self.mode = OFF
        self.t_send = float(t_init)

    # ------------------------------------------------------------------ dynamics
    def _zone_table(self, dt: float):
        """Per-zone constants for a step of ``dt`` seconds (cached): tuples of floats."""
        tab = self._decay.get(dt)
        if tab is None:
            tab = []
            for j in range(len(self.z_ua)):
                ua, g, c = self.z_ua[j], self.z_g[j], self.z_c[j]
                hsum = ua + g
                k = math.exp(-dt * hsum / c)
                gp, gc = self.z_gain[j]
                hsp, csp, hsp_n = self.z_sp[j]
                hc, cc = self.z_cap[j]
                tab.append(
                    (
                        ua,
                        g,
                        hsum,
                        k,
                        1.0 / (1.0 - k),
                        gp,
                        gc,
                        0.002 * self.z_area[j],
                        hsp,
                        csp,
                        hsp_n,
                        hc,
                        cc,
                        self.z_fan_w[j] * dt,
                    )
                )
            tab = tuple(tab)
            self._decay[dt] = tab
        return tab

    def advance(
        self,
        dt: float,
        n_sub: int,
        mode: int,
        setpoint: float,
        t_out: float,
        w_out: float,
        ghi: float,
        poa: float,
        occupancy: float,
        lights: float,
        zones_open: bool,
    ):
        """Advance ``dt`` seconds. Returns (sales_gas_kwh, sales_elec_kwh, other_gas_kwh, other_elec_kwh)."""
        # ---- passive zones: exact exponential update with an ideal thermostat
        t_a0 = self.t_a
        q_zones_to_sales = 0.0
        q_heat_o = 0.0
        q_cool_o = 0.0
        fan_o = 0.0
        c_r, c_s, c_t, c_lo, c_hi = self.cop_consts
        cop_now = c_r * (1.0 + c_s * (c_t - t_out))
        cop_now = c_lo if cop_now < c_lo else (c_hi if cop_now > c_hi else cop_now)
        eff = self.eff
        tz = self.t_z
        occ_f = 0.3 + 0.7 * occupancy  # process/plug gains of the small zones: 30 % base load
        j = 0
        for ua, g, hsum, k, inv1k, gp, gc, sol, hsp, csp, hsp_n, hc, cc, fan_dt in self._zone_table(dt):
            if zones_open:
                q = gp * occ_f + sol * ghi  # sol: small roof/window solar share, ~2 W per kW/m2
                fan_o += fan_dt
            else:
                q = gc + sol * ghi
                csp = 1e9
                hsp = hsp_n
            t_eq = (q + ua * t_out + g * t_a0) / hsum
            t0 = tz[j]
            t1 = t_eq + (t0 - t_eq) * k
            if t1 < hsp:
                q_h = ((hsp - t0 * k) * inv1k - t_eq) * hsum
                if q_h > hc:
                    q_h = hc
                t_eq += q_h / hsum
                t1 = t_eq + (t0 - t_eq) * k
                q_heat_o += q_h
            elif t1 > csp:
                q_c = (t_eq - (csp - t0 * k) * inv1k) * hsum
                if q_c > cc:
                    q_c = cc
                t_eq -= q_c / hsum
                t1 = t_eq + (t0 - t_eq) * k
                q_cool_o += q_c
            # mean zone temperature over the step for the coupling with Sales
            q_zones_to_sales += g * (0.5 * (t0 + t1))
            tz[j] = t1
            j += 1
        gas_o = q_heat_o / eff * dt
        el_o = q_cool_o / cop_now * dt + fan_o
        g_tot = self.g_tot

        # ---- Sales gains (constant over the step)
        q_int = self.gains_open * lights + self.people_sens * occupancy
        q_int_conv = self.gains_open_conv * lights + self.people_conv * self.people_sens * occupancy
        q_sol_win = self.sol_win * poa
        refr = self.refr if zones_open else self.refr_night
        sol_air = self.sol_air
        q_air_const = q_int_conv + sol_air * q_sol_win - refr + q_zones_to_sales + self.h_win_air * t_out
        q_mass_const = (
            (q_int - q_int_conv)
            + (1.0 - sol_air) * q_sol_win
            + self.sol_roof * ghi
            + (self.h_op + self.h_win_mass) * t_out
            + self.h_gr * self.t_ground
        )
        h_mass_out = self.h_mass_out
        lat = self.people_lat_kg * occupancy - self.dehum_refr

        fan_on = mode != OFF
        # infiltration follows the IDF schedule INFIL_HALF_ON_SCH: the reduced rate while the building is staffed
        # (07:30 to closing, whatever the Sales unit does), the full rate while closed
        h_inf = self.h_inf_on if zones_open else self.h_inf_off
        m_inf = self.m_inf_on if zones_open else self.m_inf_off
        m_sup = self.m_sup if fan_on else 0.0
        mcp = m_sup * CP_AIR
        if mode != self.mode:
            self.integ = 0.0  # bumpless restart of the PI loop when the mode changes
            self.mode = mode
        h_dt = dt / n_sub
        kp, ki = self.kp, self.ki_per_s * h_dt
        x_min = self.x_oa_min
        q_hmax, q_cmax, tmin, tmax, econ_max, bypass = self.ahu_consts
        c_a_dt = self.c_air / h_dt
        c_m_dt = self.c_mass / h_dt
        m_air_dt = self.m_air / h_dt
        h_ms = self.h_ms
        tarp, k_ms, h_ms_min = self.tarp, self.k_ms, self.h_ms_min
        ca_base = self.h_win_air + h_inf + g_tot + mcp
        t_a = self.t_a
        t_m = self.t_m
        w = self.w
        integ = self.integ
        q_heat = 0.0
        q_cool = 0.0
        t_send = t_a
        dt_fan = self.dt_fan
        for _ in range(n_sub):
            w_sup = w
            if mode == OFF:
                t_send = t_a
            else:
                x = x_min if mode != NIGHT else 0.0
                t_mix = x * t_out + (1.0 - x) * t_a
                t_nc = t_mix + dt_fan  # supply temperature with both coils idle (fan heat only)
                if mode == HEAT or mode == NIGHT:
                    e = setpoint - t_a
                    hi = t_nc + q_hmax / mcp
                    if hi > tmax:
                        hi = tmax
                    lo = t_nc
                    if hi < lo:
                        hi = lo
                elif mode == COOL:
                    e = setpoint - t_a
                    lo = t_nc - q_cmax / mcp
                    if lo < tmin:
                        lo = tmin
                    hi = t_nc
                    if lo > hi:
                        lo = hi
                else:
                    e = 0.0
                    lo = hi = t_nc
                if mode == HEAT or mode == COOL or mode == NIGHT:
                    base = setpoint + kp * e
                    # clamping anti-windup: the integral term stays inside the actuator range
                    integ += ki * e
                    if base + integ > hi:
                        integ = hi - base
                    elif base + integ < lo:
                        integ = lo - base
                    cmd = base + integ
                    if mode == COOL and t_out < t_a and cmd < t_nc:
                        # integrated economizer: raise the outdoor-air share to approach cmd freely
                        xe = (cmd - dt_fan - t_a) / (t_out - t_a)
                        xe = x_min if xe < x_min else (econ_max if xe > econ_max else xe)
                        x = xe
                        t_mix = x * t_out + (1.0 - x) * t_a
                        t_nc = t_mix + dt_fan
                        hi = t_nc
                    t_send = hi if cmd > hi else (lo if cmd < lo else cmd)
                elif mode == VENT_ECO and t_out < t_a:
                    xe = (MIXED_AIR_LOW_LIMIT - t_a) / (t_out - t_a)
                    xe = x_min if xe < x_min else (econ_max if xe > econ_max else xe)
                    x = xe
                    t_mix = x * t_out + (1.0 - x) * t_a
                    t_send = t_mix + dt_fan
                else:
                    t_send = t_nc
                w_mix = x * w_out + (1.0 - x) * w
                w_sup = w_mix
                if t_send > t_nc:
                    q_heat += mcp * (t_send - t_nc)
                elif t_send < t_nc:
                    ws = w_sat(t_send - dt_fan + bypass)  # the coil's leaving air, before the fan
                    if ws < w_mix:
                        w_sup = ws
                        q_cool += m_sup * (w_mix - ws) * H_FG
                    q_cool += mcp * (t_nc - t_send)
            # implicit air node, explicit mass node; the TARP coupling at the sub-step's start
            if tarp:
                d = t_m - t_a
                h_ms = k_ms * (d if d > 0.0 else -d) ** ONE_THIRD
                if h_ms < h_ms_min:
                    h_ms = h_ms_min
            ca0 = ca_base + h_ms
            t_a_new = (c_a_dt * t_a + q_air_const + h_inf * t_out + h_ms * t_m + mcp * t_send) / (c_a_dt + ca0)
            t_m = t_m + (h_ms * (t_a - t_m) + q_mass_const - h_mass_out * t_m) / c_m_dt
            t_a = t_a_new
            # moisture of Sales
            dehum = lat if lat > 0.0 else (lat if w > 0.004 else 0.0)
            w = (m_air_dt * w + m_sup * w_sup + m_inf * w_out + dehum) / (m_air_dt + m_sup + m_inf)
            if w < 1e-5:
                w = 1e-5
        self.t_a = t_a
        self.t_m = t_m
        self.w = w
        self.integ = integ
        self.t_send = t_send
        sub = h_dt / J_PER_KWH
        gas_s = q_heat / eff * sub
        el_s = (q_cool / cop_now + (self.fan_w if fan_on else 0.0) * n_sub) * sub
        return gas_s, el_s, gas_o / J_PER_KWH, el_o / J_PER_KWH
