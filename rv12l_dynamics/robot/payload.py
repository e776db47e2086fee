"""The torch (or any tool) carried on the tool frame, as a rigid-body payload."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rv12l_dynamics.errors import InputError
from rv12l_dynamics.robot.urdf import INERTIA_TOLERANCE


@dataclass(frozen=True)
class Payload:
    """A rigid body fixed to the tool frame.

    Attributes:
        mass_kg: Mass in kg (zero means no payload).
        com_m: Centre of mass in the tool frame, metres.
        inertia_kgm2: Principal moments (Ixx, Iyy, Izz) about the centre of mass, in
            axes parallel to the tool frame, kg m^2. A full 3x3 tensor is accepted too.
    """

    mass_kg: float = 12.0
    com_m: tuple[float, float, float] = (0.0, 0.0, 0.10)
    inertia_kgm2: tuple = (0.06, 0.06, 0.03)
    inertia_matrix: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        mass = float(self.mass_kg)
        com = np.asarray(self.com_m, dtype=float)
        inertia = np.asarray(self.inertia_kgm2, dtype=float)
        if not np.isfinite(mass) or mass < 0.0:
            raise InputError(f'payload mass must be a finite number >= 0 kg, got {self.mass_kg!r}')
        if com.shape != (3,) or not np.all(np.isfinite(com)):
            raise InputError(f'payload centre of mass must be 3 finite numbers (m), got {self.com_m!r}')
        if inertia.shape == (3,):
            inertia = np.diag(inertia)
        if inertia.shape != (3, 3) or not np.all(np.isfinite(inertia)):
            raise InputError(
                f'payload inertia must be 3 principal moments or a 3x3 tensor (kg m^2), '
                f'got {self.inertia_kgm2!r}')
        if not np.allclose(inertia, inertia.T):
            raise InputError('payload inertia tensor must be symmetric')
        moments = np.linalg.eigvalsh(inertia)  # ascending, kg m^2
        if moments[0] < -1e-12:
            raise InputError('payload inertia tensor must be positive semi-definite')
        # As check_urdf judges a link's <inertia>, with its tolerance for rounded moments.
        if moments[2] > moments[0] + moments[1] + INERTIA_TOLERANCE * max(float(np.sum(moments)), 1e-300):
            shown = ', '.join(f'{m:.6g}' for m in moments)
            raise InputError(f'payload inertia breaks the triangle inequality: principal moments {shown} kg m^2, '
                             'the largest above the sum of the other two (no body has such)')
        object.__setattr__(self, 'mass_kg', mass)
        object.__setattr__(self, 'com_m', tuple(float(x) for x in com))
        object.__setattr__(self, 'inertia_matrix', inertia)

    @classmethod
    def none(cls) -> Payload:
        """No payload: the bare arm."""
        return cls(mass_kg=0.0, com_m=(0.0, 0.0, 0.0), inertia_kgm2=(0.0, 0.0, 0.0))

    @property
    def is_empty(self) -> bool:
        return self.mass_kg == 0.0 and not np.any(self.inertia_matrix)


DEFAULT_TORCH = Payload()
"""The 12 kg welding torch of the model notes: COM 0.10 m along tool0 z."""
