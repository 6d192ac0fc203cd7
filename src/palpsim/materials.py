"""Material library: linear-elastic (+ optional Prony-series viscoelastic) solids.

All fields are SI. Each named material carries its source. Viscoelastic
parameters are a normalised Prony series on the shear/Young's modulus:

    E(t) = E_inf + sum_k E_k exp(-t / tau_k),   E(0) = E_inf + sum_k E_k

``E`` below is the *long-term* (relaxed, quasi-static) modulus ``E_inf`` that an
indentation test held to equilibrium measures; ``prony`` lists (g_k, tau_k) with
g_k = E_k / E_inf (dimensionless) and tau_k in s.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .errors import ConfigError, check_positive, check_range

__all__ = ["Material", "MATERIALS", "get_material", "register_material"]


@dataclass(frozen=True)
class Material:
    """An isotropic solid.

    Attributes:
        name: identifier used in configs.
        E: long-term Young's modulus [Pa].
        nu: Poisson's ratio [-], 0 <= nu < 0.5.
        density: mass density [kg/m^3].
        prony: viscoelastic Prony terms ((g_k [-], tau_k [s]), ...); empty = purely elastic.
        source: where the numbers come from.
    """

    name: str
    E: float
    nu: float
    density: float
    prony: tuple[tuple[float, float], ...] = field(default=())
    source: str = "user-defined"

    def __post_init__(self) -> None:
        p = f"materials.{self.name}"
        check_positive(f"{p}.E", self.E, "Pa")
        check_range(f"{p}.nu", self.nu, 0.0, 0.5, hi_inclusive=False)
        check_positive(f"{p}.density", self.density, "kg/m^3")
        for k, term in enumerate(self.prony):
            if len(term) != 2:
                raise ConfigError(f"{p}.prony[{k}]", term, "a pair (g [-], tau [s])")
            check_range(f"{p}.prony[{k}].g", term[0], 0.0, None, unit="(dimensionless)")
            check_positive(f"{p}.prony[{k}].tau", term[1], "s")

    @property
    def E_instant(self) -> float:
        """Instantaneous (glassy) Young's modulus E(0) [Pa]."""
        return self.E * (1.0 + sum(g for g, _ in self.prony))

    @property
    def shear_modulus(self) -> float:
        """Long-term shear modulus G = E / (2 (1 + nu)) [Pa]."""
        return self.E / (2.0 * (1.0 + self.nu))

    def relaxation_modulus(self, t: float) -> float:
        """E(t) [Pa] at time t [s] after a step strain."""
        import math

        return self.E * (1.0 + sum(g * math.exp(-t / tau) for g, tau in self.prony))


# Gelatin viscoelasticity: assumed, single Prony term. Gelatin gels relax
# little (they are close to elastic, crosslinked networks): we take 10 %
# relaxation with tau = 2 s, order-of-magnitude of stress-relaxation data
# reported for 5-10 % gelatin (assumed: no value in the seed papers).
_GELATIN_PRONY = ((0.10, 2.0),)
# Silicone RTV6166 gel: assumed two-term Prony series (soft silicone gels relax
# ~20-30 % within seconds to tens of seconds); g = (0.15, 0.10), tau = (0.1 s, 10 s).
# Assumed: no published relaxation data for RTV6166 at 4:6 found; config value.
_RTV6166_PRONY = ((0.15, 0.1), (0.10, 10.0))

MATERIALS: dict[str, Material] = {
    m.name: m
    for m in (
        Material(
            "gelatin_18kPa", 18.1e3, 0.49, 1040.0, _GELATIN_PRONY,
            "E: Otte et al. 2016 (seed 000), measured; nu 0.49 and density 1040 kg/m^3 assumed "
            "(gelatin nu 0.45-0.5, rho 1030-1050 kg/m^3, docs/hardware.md U)",
        ),
        Material(
            "gelatin_38kPa", 38.0e3, 0.49, 1040.0, _GELATIN_PRONY,
            "E: Otte et al. 2016 (seed 000); nu, density assumed as gelatin_18kPa",
        ),
        Material(
            "gelatin_83kPa", 82.7e3, 0.49, 1040.0, _GELATIN_PRONY,
            "E: Otte et al. 2016 (seed 000); nu, density assumed as gelatin_18kPa",
        ),
        Material(
            "rtv6166", 15.3e3, 0.49, 980.0, _RTV6166_PRONY,
            "RTV6166 4:6 silicone gel (seed 001 matrix): E 15.3 kPa, rho 980 kg/m^3 (2H, "
            "docs/hardware.md); nu 0.499 reported, 0.49 used (FE conditioning; P2 does not lock "
            "at 0.49); Prony terms assumed",
        ),
        Material(
            "rtv615", 0.86e6, 0.49, 1020.0, (),
            "RTV615 10:1 silicone rubber (seed 001 nodules): initial tensile slope 0.86 MPa "
            "(C, ASTM D412 pull test fit, docs/hardware.md); nu 0.49 and density 1020 kg/m^3 "
            "assumed (typical filled PDMS)",
        ),
    )
}


def register_material(material: Material) -> Material:
    """Add a user-defined material to the library (name must be new)."""
    if material.name in MATERIALS:
        raise ConfigError("materials.name", material.name, f"a name not in {sorted(MATERIALS)}")
    MATERIALS[material.name] = material
    return material


def get_material(name: str | Material) -> Material:
    """Look up a material by name (a :class:`Material` passes through)."""
    if isinstance(name, Material):
        return name
    try:
        return MATERIALS[name]
    except KeyError:
        raise ConfigError("material", name, f"one of {sorted(MATERIALS)}") from None
