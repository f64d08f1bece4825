"""Physical constants and reference tables of the HVACSupermarket-v0 simulator, with units and sources.

Air and water properties, the Magnus coefficients of the saturation vapour pressure, the DOE file's
under-slab temperatures and the TARP inside-convection coefficients: shared by the parameters
(:mod:`hvac_gym.params`), the physics and the weather generator.
"""

from __future__ import annotations

CP_AIR = 1005.0  # J/(kg K), specific heat of dry air at 20 C (ASHRAE Fundamentals ch. 1)
RHO_AIR = 1.2  # kg/m3, air density at 20 C, sea level (ASHRAE Fundamentals ch. 1)
H_FG = 2.45e6  # J/kg, latent heat of vaporisation of water at ~20 C (ASHRAE Fundamentals ch. 1)
P_ATM = 101325.0  # Pa, standard atmosphere
#: Magnus form of the saturation vapour pressure over water, ``A exp(B t / (t + C))`` in Pa with t in C
#: (Alduchov & Eskridge 1996): one set of coefficients for the simulator (physics) and the weather checks
MAGNUS_A, MAGNUS_B, MAGNUS_C = 610.94, 17.625, 243.04

#: IDF: Site:GroundTemperature:BuildingSurface of the shipped DOE file (Chicago), C, January..December: the
#: temperature under the slab, which the DOE models hold near the indoor temperature.
DOE_SLAB_GROUND_TEMPERATURES = (
    19.527,
    19.502,
    19.536,
    19.598,
    20.002,
    21.640,
    22.225,
    22.375,
    21.449,
    20.121,
    19.802,
    19.633,
)
#: K, half the annual swing of Chicago's monthly outdoor temperature, against which the DOE values above swing
#: by half their range (``hvac_gym.energyplus.idf.CHICAGO_HALF_SWING``, the same rule as the EnergyPlus backend).
CHICAGO_HALF_SWING = 13.95

#: TARP natural convection at an inside surface, ``h = C |dT|^(1/3)`` W/(m2 K) (EnergyPlus Engineering Reference,
#: "TARP Algorithm", after Walton 1983): vertical surface 1.31; horizontal surface (|cos tilt| = 1), heat flow
#: up (unstable) 9.482 / (7.238 - 1) and heat flow down (stable) 1.810 / (1.382 + 1).
TARP_VERTICAL = 1.31
TARP_UNSTABLE = 9.482 / (7.238 - 1.0)
TARP_STABLE = 1.810 / (1.382 + 1.0)
#: W/(m2 K), EnergyPlus's lower limit of an inside convection coefficient (``LowHConvLimit``, Engineering
#: Reference "Inside Convection"), so that the coupling stays finite-positive at equal temperatures
TARP_H_MIN = 0.1
