"""Write aerosonde.xml, the JSBSim model of the Aerosonde UAV, from the published data.

Source: Beard & McLain, *Small Unmanned Aircraft* (2012), appendix E (the figures are the constants
below).  Run ``python aircraft/aerosonde/make_aerosonde.py`` to
regenerate the XML after changing a number here; the XML is committed so JSBSim never needs
this script.

Conventions, checked against JSBSim's:

- the book's δe > 0 (trailing edge down) pitches nose down (Cmδe < 0): the same sense as
  ``fcs/elevator-cmd-norm > 0``, so ``fcs/elevator-pos-rad = +δe``;
- δa > 0 rolls right (Clδa > 0), like ``fcs/aileron-cmd-norm > 0``;
- δr > 0 yaws nose left (Cnδr < 0), like ``fcs/rudder-cmd-norm > 0``;
- α, β, p, q, r and the body/wind force axes match (JSBSim's SIDE force is positive to the
  right, so CYβ < 0 is kept as is);
- the book's Jxz = ∫xz dm in body axes equals the structural-frame product (both x and z flip),
  written with ``negated_crossproduct_inertia="false"``.

Lift and drag follow the book's nonlinear model (eq. 4.9-4.11): a sigmoid σ(α) (M, α0) blends
the linear lift curve into a flat plate, and drag is the parabolic polar
CDp + (CL0 + CLα α)² / (π e AR).  Both are tabulated over α because JSBSim tables are cheaper
than the same expression written as functions.

Thrust: the book's propeller law T = ½ ρ S_prop C_prop ((k δt)² − V²), floored at 0, with
k = 35 m/s (the book's k_motor = 80 gives 800 N of static thrust); it is an FCS function of the
throttle and true airspeed applied as an external body force through the CG, so it is stable
from the first step and falls with airspeed.  A zero-power electric engine with a ``direct``
thruster exists only so that JSBSim creates the throttle channel that its trim routine drives.
"""

from __future__ import annotations

import math
from pathlib import Path

# --- published data (SI) ---
MASS_KG = 13.5
JX, JY, JZ, JXZ = 0.8244, 1.135, 1.759, 0.1204
S_M2, B_M, C_M = 0.55, 2.8956, 0.18994
CL0, CL_ALPHA, CL_Q, CL_DE = 0.28, 3.45, 0.0, -0.36
CD0, CD_ALPHA, CD_P = 0.03, 0.30, 0.0437
CM0, CM_ALPHA, CM_Q, CM_DE = -0.02338, -0.38, -3.6, -0.5
E_OSWALD, ALPHA0_RAD, M_BLEND = 0.9, 0.4712, 50.0
CY_B, CY_DR = -0.98, -0.17
CL_B, CL_P, CL_R, CL_DA, CL_DR = -0.12, -0.26, 0.14, 0.08, 0.105
CN_B, CN_P, CN_R, CN_DA, CN_DR = 0.25, 0.022, -0.35, 0.06, -0.032
# --- our choices ---
S_PROP_M2, C_PROP, K_MOTOR_MPS = 0.2027, 1.0, 35.0
ELEVATOR_MAX_RAD = math.radians(30.0)
AILERON_MAX_RAD = math.radians(25.0)
RUDDER_MAX_RAD = math.radians(25.0)

M_PER_FT = 0.3048
AR = B_M**2 / S_M2


def sigma(alpha: float) -> float:
    """The book's blending function σ(α) (eq. 4.10), overflow-safe."""
    a = min(-M_BLEND * (alpha - ALPHA0_RAD), 700.0)
    b = min(M_BLEND * (alpha + ALPHA0_RAD), 700.0)
    return (1.0 + math.exp(a) + math.exp(b)) / ((1.0 + math.exp(a)) * (1.0 + math.exp(b)))


def cl_alpha(alpha: float) -> float:
    s = sigma(alpha)
    flat_plate = 2.0 * math.copysign(1.0, alpha) * math.sin(alpha) ** 2 * math.cos(alpha)
    return (1.0 - s) * (CL0 + CL_ALPHA * alpha) + s * flat_plate


def cd_alpha(alpha: float) -> float:
    s = sigma(alpha)
    polar = CD_P + (CL0 + CL_ALPHA * alpha) ** 2 / (math.pi * E_OSWALD * AR)
    # past the stall the polar's drag is capped by the flat plate's, 2 sin²α
    return (1.0 - s) * polar + s * max(polar, 2.0 * math.sin(alpha) ** 2)


def alpha_cl_max() -> float:
    """Angle of attack of the lift peak (rad), to 0.001 rad."""
    return max((i * 0.001 for i in range(0, 800)), key=cl_alpha)


def alpha_grid() -> list[float]:
    coarse = [i * 0.05 for i in range(-20, 21)]  # -1.0 .. 1.0 rad
    fine = [0.30 + i * 0.01 for i in range(31)]  # the stall, 0.30 .. 0.60
    fine += [-0.60 + i * 0.01 for i in range(31)]  # its mirror
    return sorted({round(a, 4) for a in coarse + fine})


def table(fn) -> str:
    rows = "\n".join(f"                  {a:8.4f}  {fn(a):9.5f}" for a in alpha_grid())
    return (
        "<table>\n                <independentVar>aero/alpha-rad</independentVar>\n"
        f"                <tableData>\n{rows}\n                </tableData>\n              </table>"
    )


def coeff(name: str, description: str, factors: list[str], value: float | None = None, tab: str | None = None) -> str:
    props = "\n".join(f"              <property>{p}</property>" for p in factors)
    tail = f"\n              <value>{value:.6g}</value>" if value is not None else f"\n              {tab}"
    return (
        f'          <function name="aero/coefficient/{name}">\n'
        f"            <description>{description}</description>\n"
        f"            <product>\n{props}{tail}\n            </product>\n"
        f"          </function>"
    )


def contact(name: str, x: float, y: float, z: float) -> str:
    return f"""    <contact type="STRUCTURE" name="{name}">
      <location unit="M"> <x> {x} </x> <y> {y} </y> <z> {z} </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <spring_coeff unit="N/M"> 2000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 200 </damping_coeff>
    </contact>"""


def surface(name: str, cmd: str, trim: str, max_rad: float) -> str:
    return f"""    <channel name="{name}">
      <summer name="fcs/{name}-sum">
        <input>fcs/{cmd}-cmd-norm</input>
        <input>fcs/{trim}-trim-cmd-norm</input>
        <clipto> <min> -1 </min> <max> 1 </max> </clipto>
        <output>fcs/{cmd}-pos-norm</output>
      </summer>
      <aerosurface_scale name="fcs/{cmd}-scale">
        <input>fcs/{cmd}-pos-norm</input>
        <range> <min> {-max_rad:.6f} </min> <max> {max_rad:.6f} </max> </range>
        <output>fcs/{cmd}-pos-rad</output>
      </aerosurface_scale>
    </channel>"""


def build() -> str:
    qS, qSb, qSc = "aero/qbar-area", ["aero/qbar-area", "metrics/bw-ft"], ["aero/qbar-area", "metrics/cbarw-ft"]
    half_rho_sp = 0.5 * S_PROP_M2 / M_PER_FT**2 * C_PROP  # ft²; times rho [slug/ft³] and fps² -> lbf
    k_fps = K_MOTOR_MPS / M_PER_FT
    lift = "\n".join(
        [
            coeff("CLalpha", "Lift with the book's stall blending", [qS], tab=table(cl_alpha)),
            coeff("CLde", "Lift due to elevator", [qS, "fcs/elevator-pos-rad"], CL_DE),
        ]
    )
    drag = coeff("CDalpha", "Parabolic polar, flat plate past the stall", [qS], tab=table(cd_alpha))
    side = "\n".join(
        [
            coeff("CYb", "Side force due to sideslip", [qS, "aero/beta-rad"], CY_B),
            coeff("CYdr", "Side force due to rudder", [qS, "fcs/rudder-pos-rad"], CY_DR),
        ]
    )
    roll = "\n".join(
        [
            coeff("Clb", "Roll moment due to sideslip", qSb + ["aero/beta-rad"], CL_B),
            coeff("Clp", "Roll damping", qSb + ["aero/bi2vel", "velocities/p-aero-rad_sec"], CL_P),
            coeff("Clr", "Roll moment due to yaw rate", qSb + ["aero/bi2vel", "velocities/r-aero-rad_sec"], CL_R),
            coeff("Clda", "Roll moment due to aileron", qSb + ["fcs/aileron-pos-rad"], CL_DA),
            coeff("Cldr", "Roll moment due to rudder", qSb + ["fcs/rudder-pos-rad"], CL_DR),
        ]
    )
    pitch = "\n".join(
        [
            coeff("Cm0", "Pitch moment at zero alpha", qSc, CM0),
            coeff("Cmalpha", "Pitch moment due to alpha", qSc + ["aero/alpha-rad"], CM_ALPHA),
            coeff("Cmq", "Pitch damping", qSc + ["aero/ci2vel", "velocities/q-aero-rad_sec"], CM_Q),
            coeff("Cmde", "Pitch moment due to elevator", qSc + ["fcs/elevator-pos-rad"], CM_DE),
        ]
    )
    yaw = "\n".join(
        [
            coeff("Cnb", "Yaw moment due to sideslip", qSb + ["aero/beta-rad"], CN_B),
            coeff("Cnp", "Yaw moment due to roll rate", qSb + ["aero/bi2vel", "velocities/p-aero-rad_sec"], CN_P),
            coeff("Cnr", "Yaw damping", qSb + ["aero/bi2vel", "velocities/r-aero-rad_sec"], CN_R),
            coeff("Cnda", "Yaw moment due to aileron", qSb + ["fcs/aileron-pos-rad"], CN_DA),
            coeff("Cndr", "Yaw moment due to rudder", qSb + ["fcs/rudder-pos-rad"], CN_DR),
        ]
    )
    contacts = "\n".join(
        [
            contact("NOSE", -0.5, 0.0, -0.15),
            contact("LEFT_WING_TIP", 0.1, -1.45, 0.0),
            contact("RIGHT_WING_TIP", 0.1, 1.45, 0.0),
            contact("TAIL", 1.2, 0.0, -0.1),
        ]
    )
    return f"""<?xml version="1.0"?>
<!-- Generated by make_aerosonde.py from Beard & McLain, Small Unmanned Aircraft, app. E. Edit the script, not this file. -->
<fdm_config name="aerosonde" version="2.0" release="ALPHA">
  <fileheader>
    <author> flowtrack </author>
    <description> Aerosonde small UAV (13.5 kg, 2.9 m span) from published data; thrust law applied as an external force </description>
  </fileheader>

  <metrics>
    <wingarea unit="M2"> {S_M2} </wingarea>
    <wingspan unit="M"> {B_M} </wingspan>
    <chord unit="M"> {C_M} </chord>
    <htailarea unit="M2"> 0 </htailarea>
    <htailarm unit="M"> 0 </htailarm>
    <vtailarea unit="M2"> 0 </vtailarea>
    <vtailarm unit="M"> 0 </vtailarm>
    <location name="AERORP" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
    <location name="EYEPOINT" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
    <location name="VRP" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
  </metrics>

  <mass_balance negated_crossproduct_inertia="false">
    <ixx unit="KG*M2"> {JX} </ixx>
    <iyy unit="KG*M2"> {JY} </iyy>
    <izz unit="KG*M2"> {JZ} </izz>
    <ixy unit="KG*M2"> 0 </ixy>
    <ixz unit="KG*M2"> {JXZ} </ixz>
    <iyz unit="KG*M2"> 0 </iyz>
    <emptywt unit="KG"> {MASS_KG} </emptywt>
    <location name="CG" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
  </mass_balance>

  <ground_reactions>
{contacts}
  </ground_reactions>

  <external_reactions>
    <force name="thrust" frame="BODY" unit="LBS">
      <location unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
      <direction> <x> 1 </x> <y> 0 </y> <z> 0 </z> </direction>
    </force>
  </external_reactions>

  <propulsion>
    <engine file="aerosonde_throttle_stub">
      <location unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
      <orient unit="DEG"> <roll> 0 </roll> <pitch> 0 </pitch> <yaw> 0 </yaw> </orient>
      <thruster file="direct">
        <location unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
        <orient unit="DEG"> <roll> 0 </roll> <pitch> 0 </pitch> <yaw> 0 </yaw> </orient>
      </thruster>
    </engine>
  </propulsion>

  <flight_control name="aerosonde">
{surface("pitch", "elevator", "pitch", ELEVATOR_MAX_RAD)}
{surface("roll", "aileron", "roll", AILERON_MAX_RAD)}
{surface("yaw", "rudder", "yaw", RUDDER_MAX_RAD)}
    <channel name="thrust">
      <fcs_function name="fcs/thrust-lbs">
        <description> T = 1/2 rho S_prop C_prop ((k throttle)^2 - V^2), floored at 0 </description>
        <function>
          <product>
            <value> {half_rho_sp:.6f} </value>
            <property>atmosphere/rho-slugs_ft3</property>
            <difference>
              <product>
                <value> {k_fps**2:.4f} </value>
                <property>fcs/throttle-pos-norm</property>
                <property>fcs/throttle-pos-norm</property>
              </product>
              <product>
                <property>velocities/vt-fps</property>
                <property>velocities/vt-fps</property>
              </product>
            </difference>
          </product>
        </function>
        <clipto> <min> 0 </min> <max> 1000 </max> </clipto>
        <output>external_reactions/thrust/magnitude</output>
      </fcs_function>
    </channel>
  </flight_control>

  <aerodynamics>
    <!-- the trim brackets alpha inside these limits: up to the lift peak, so that the
         bracket holds the attached-flow solution at every speed above the stall -->
    <alphalimits unit="RAD"> <min> -0.35 </min> <max> {alpha_cl_max():.4f} </max> </alphalimits>
    <axis name="LIFT">
{lift}
    </axis>
    <axis name="DRAG">
{drag}
    </axis>
    <axis name="SIDE">
{side}
    </axis>
    <axis name="ROLL">
{roll}
    </axis>
    <axis name="PITCH">
{pitch}
    </axis>
    <axis name="YAW">
{yaw}
    </axis>
  </aerodynamics>
</fdm_config>
"""


if __name__ == "__main__":
    here = Path(__file__).resolve().parent
    (here / "aerosonde.xml").write_text(build())
    print(f"wrote {here / 'aerosonde.xml'}")
