"""Physical parameters of the acrobot and the preset files in ``models/``.

The parameters are documented data: each preset is a TOML file with units in comments and a
``source`` string. :func:`load_model` reads a preset by name or a model file by path and
validates every field, so that a wrong number fails here with the field's name and not deep
inside a solver.
"""

from __future__ import annotations

import math
import sys
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = [
    "DEFAULT_MODEL",
    "AcrobotParams",
    "available_models",
    "data_dir",
    "load_model",
    "read_toml",
]

DEFAULT_MODEL = "banavar_mahindrakar"


def data_dir(kind: str) -> Path:
    """Directory holding the shipped ``models`` or ``problems`` files.

    An installed wheel carries a copy in ``acrobot_ocp/_data``; a source checkout (editable
    install, or tests run from the repository) uses the top-level folder.
    """
    packaged = Path(__file__).resolve().parent / "_data" / kind
    if packaged.is_dir():
        return packaged
    return Path(__file__).resolve().parent.parent / kind


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file, turning a syntax error into a one-line ``ValueError``."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ValueError(f"{path}: is a directory, not a TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: malformed TOML: {exc}") from None


@dataclass(frozen=True)
class AcrobotParams:
    """Parameters of a two-link acrobot with the torque at the elbow.

    Parameters
    ----------
    m1, m2 : float
        Link masses, kg.
    l1, l2 : float
        Link lengths, m.
    lc1, lc2 : float
        Distance from each link's joint to its centre of mass, m; ``0 <= lc <= l``.
    I1, I2 : float
        Moments of inertia about the centres of mass, kg m^2.
    g : float
        Gravitational acceleration, m/s^2.
    b1, b2 : float, optional
        Viscous joint damping, N m s/rad (default 0: the conservative acrobot of the paper).
    name, source : str
        Preset name and where the numbers come from.

    Notes
    -----
    The constants of the paper,

    .. math::

        c_1 = m_1 l_{c1}^2 + m_2 l_1^2 + I_1,\\quad c_2 = m_2 l_{c2}^2 + I_2,\\quad
        c_3 = m_2 l_1 l_{c2},\\quad c_4 = m_1 l_{c1} + m_2 l_1,\\quad c_5 = m_2 l_{c2},

    are available as properties.
    """

    m1: float
    m2: float
    l1: float
    l2: float
    lc1: float
    lc2: float
    I1: float
    I2: float
    g: float = 9.81
    b1: float = 0.0
    b2: float = 0.0
    name: str = "custom"
    source: str = ""

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name in ("name", "source"):
                if not isinstance(getattr(self, f.name), str):
                    raise ValueError(f"model parameter {f.name!r} must be a string")
                continue
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"model parameter {f.name!r} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"model parameter {f.name!r} must be finite, got {value!r}")
            object.__setattr__(self, f.name, float(value))
        for key in ("m1", "m2", "l1", "l2", "I1", "I2", "g"):
            if getattr(self, key) <= 0.0:
                raise ValueError(
                    f"model parameter {key!r} must be positive, got {getattr(self, key)!r}"
                )
        for key in ("b1", "b2"):
            if getattr(self, key) < 0.0:
                raise ValueError(
                    f"model parameter {key!r} (damping) must be >= 0, got {getattr(self, key)!r}"
                )
        for lc, l in (("lc1", "l1"), ("lc2", "l2")):
            if not 0.0 <= getattr(self, lc) <= getattr(self, l):
                raise ValueError(
                    f"model parameter {lc!r} = {getattr(self, lc)!r} must lie in "
                    f"[0, {l}] = [0, {getattr(self, l)!r}]"
                )
        if self.lc2 == 0.0:
            raise ValueError("model parameter 'lc2' must be positive: the elbow must be actuated")

    @property
    def c1(self) -> float:
        return self.m1 * self.lc1**2 + self.m2 * self.l1**2 + self.I1

    @property
    def c2(self) -> float:
        return self.m2 * self.lc2**2 + self.I2

    @property
    def c3(self) -> float:
        return self.m2 * self.l1 * self.lc2

    @property
    def c4(self) -> float:
        return self.m1 * self.lc1 + self.m2 * self.l1

    @property
    def c5(self) -> float:
        return self.m2 * self.lc2

    @property
    def constants(self) -> dict[str, float]:
        """The paper's constants ``c1..c5``."""
        return {f"c{i}": getattr(self, f"c{i}") for i in range(1, 6)}

    @property
    def damped(self) -> bool:
        return self.b1 != 0.0 or self.b2 != 0.0

    @property
    def numeric(self) -> dict[str, float]:
        """The numeric fields only, keyed by field name (for substitution)."""
        return {k: v for k, v in asdict(self).items() if k not in ("name", "source")}

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, origin: str = "model") -> AcrobotParams:
        """Build from a mapping, rejecting unknown or missing keys with their names."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"{origin}: unknown model key(s) {unknown}; allowed: {sorted(known)}")
        required = {"m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2"}
        missing = sorted(required - set(data))
        if missing:
            raise ValueError(f"{origin}: missing model key(s) {missing}")
        try:
            return cls(**data)
        except ValueError as exc:
            raise ValueError(f"{origin}: {exc}") from None


def available_models() -> list[str]:
    """Names of the shipped presets."""
    return sorted(p.stem for p in data_dir("models").glob("*.toml"))


def load_model(name_or_path: str | Path | None = None) -> AcrobotParams:
    """Load a preset by name (``"spong1995"``) or a model TOML file by path.

    Parameters
    ----------
    name_or_path : str or Path, optional
        A preset name from ``models/`` or a path to a ``.toml`` file; default
        ``"banavar_mahindrakar"``.

    Raises
    ------
    ValueError
        Unknown preset, malformed TOML, unknown keys or invalid values (the message names the
        field).
    """
    if name_or_path is None:
        name_or_path = DEFAULT_MODEL
    candidate = Path(name_or_path)
    # is_file, not exists: a folder named like a preset (or "models") must not shadow it.
    if candidate.suffix == ".toml" or candidate.is_file():
        path = candidate
    else:
        path = data_dir("models") / f"{name_or_path}.toml"
        if not path.exists():
            raise ValueError(
                f"unknown model preset {str(name_or_path)!r}; available: {available_models()}"
            )
    data = read_toml(path)
    data.setdefault("name", path.stem)
    return AcrobotParams.from_dict(data, origin=str(path))
