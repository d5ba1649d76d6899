r"""Materials: the metallic-roughness and specular-glossiness pytrees.

Their fields' specifications, defaults and conversions, and :func:`check_material`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any, Literal

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import checkify
from jaxtyping import Array, ArrayLike, Float

from jaxpbr._math import (
    register_pytree,
    safe_sqrt,
)
from jaxpbr.brdf._terms import _DEFAULT_DIELECTRIC_F0

# --------------------------------------------------------------------------------
# Materials
# --------------------------------------------------------------------------------


def _is_concrete(x: Any) -> bool:
    return not isinstance(x, jax.core.Tracer)


def _as_float_array(name: str, value: Any, dtype: Any) -> Array:
    try:
        arr = jnp.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as err:
        raise TypeError(
            f"{name} must be a real array, got {type(value).__name__}"
        ) from err
    return arr


def _field_dtype(values: list[Any]) -> Any:
    # The dtype comes from the fields given as arrays; Python scalars, lists and
    # tuples (and the defaults) are weakly typed and take it, as JAX's own
    # promotion does, so defaults never promote a float32 material to float64.
    arrays = [v for v in values if isinstance(v, jax.Array | np.ndarray | np.generic)]
    dtype = jnp.result_type(*arrays) if arrays else jnp.result_type(float)
    if jnp.issubdtype(dtype, jnp.integer) or dtype == jnp.bool_:
        dtype = jnp.result_type(float)
    if not jnp.issubdtype(dtype, jnp.floating):
        raise TypeError(f"material parameters must be real numbers, got dtype {dtype}")
    return dtype


@dataclasses.dataclass(frozen=True)
class _Spec:
    rgb: bool
    low: float
    high: float
    # Only the IOR may be +inf (glTF's way of saying f0 = 1); every other field
    # must be finite even where its range is unbounded.
    allow_inf: bool = False


def _validate_fields(cls_name: str, obj: Any, specs: dict[str, _Spec]) -> None:
    """Converts fields to arrays, checks shapes always and ranges when concrete."""
    dtype = _field_dtype([getattr(obj, f) for f in specs])
    batch_shapes = []
    for name, spec in specs.items():
        value = getattr(obj, name)
        if value is None:
            continue
        arr = _as_float_array(f"{cls_name}.{name}", value, dtype)
        if spec.rgb:
            if arr.ndim == 0 or arr.shape[-1] != 3:
                raise ValueError(
                    f"{cls_name}.{name} must have a trailing RGB axis of size 3, "
                    f"got shape {arr.shape}"
                )
            batch_shapes.append((name, arr.shape[:-1]))
        else:
            batch_shapes.append((name, arr.shape))
        object.__setattr__(obj, name, arr)
        if _is_concrete(arr):
            host = np.asarray(arr)
            bad = np.isnan(host) if spec.allow_inf else ~np.isfinite(host)
            if bad.any():
                raise ValueError(
                    f"{cls_name}.{name} must be finite, got {host[bad][:3]}"
                )
            if (host < spec.low).any() or (host > spec.high).any():
                raise ValueError(
                    f"{cls_name}.{name} must lie in [{spec.low}, {spec.high}], got "
                    f"values from {host.min()} to {host.max()}"
                )
    try:
        np.broadcast_shapes(*(s for _, s in batch_shapes))
    except ValueError:
        desc = ", ".join(f"{n}: {s}" for n, s in batch_shapes)
        raise ValueError(
            f"{cls_name} fields have batch shapes that do not broadcast ({desc})"
        ) from None


def _batch_shape(obj: Any, specs: dict[str, _Spec]) -> tuple[int, ...]:
    shapes = []
    for name, spec in specs.items():
        value = getattr(obj, name)
        if value is not None:
            shapes.append(value.shape[:-1] if spec.rgb else value.shape)
    return tuple(np.broadcast_shapes(*shapes))


def _broadcast_batch(obj: Any, specs: dict[str, _Spec], batch: tuple[int, ...]) -> Any:
    fields = {}
    for name, spec in specs.items():
        value = getattr(obj, name)
        if value is not None:
            value = jnp.broadcast_to(value, (*batch, 3) if spec.rgb else batch)
        fields[name] = value
    return _unchecked(type(obj), fields)


def _index_batch(obj: Any, specs: dict[str, _Spec], index: Any) -> Any:
    items = index if isinstance(index, tuple) else (index,)
    if any(i is Ellipsis for i in items):
        raise IndexError("material indexing does not support '...'")
    full = _broadcast_batch(obj, specs, _batch_shape(obj, specs))
    return jax.tree_util.tree_map(lambda x: x[index], full)


def _unchecked(cls: type, fields: dict[str, Any]) -> Any:
    """Builds a material from already validated arrays, skipping __post_init__."""
    obj: Any = object.__new__(cls)
    for name, value in fields.items():
        object.__setattr__(obj, name, value)
    return obj


_MR_SPECS = {
    "base_color": _Spec(True, 0.0, 1.0),
    "metallic": _Spec(False, 0.0, 1.0),
    "perceptual_roughness": _Spec(False, 0.0, 1.0),
    "reflectance": _Spec(False, 0.0, 1.0),
    "ior": _Spec(False, 1.0, math.inf, allow_inf=True),
    "specular_factor": _Spec(False, 0.0, 1.0),
    "specular_color": _Spec(True, 0.0, math.inf),
    "clearcoat": _Spec(False, 0.0, 1.0),
    "clearcoat_perceptual_roughness": _Spec(False, 0.0, 1.0),
    "anisotropy_strength": _Spec(False, 0.0, 1.0),
    "anisotropy_rotation": _Spec(False, -math.inf, math.inf),
    "sheen_color": _Spec(True, 0.0, 1.0),
    "sheen_perceptual_roughness": _Spec(False, 0.0, 1.0),
    "diffuse_transmission": _Spec(False, 0.0, 1.0),
    "diffuse_transmission_color": _Spec(True, 0.0, 1.0),
}

# Parameters that switch an extension on, and the companions that get a default
# when the extension is on (the glTF extension's default value).
_EXTENSION_DEFAULTS: dict[str, dict[str, Any]] = {
    "clearcoat": {"clearcoat_perceptual_roughness": 0.0},
    "anisotropy_strength": {"anisotropy_rotation": 0.0},
    "sheen_color": {"sheen_perceptual_roughness": 0.0},
    "diffuse_transmission": {"diffuse_transmission_color": (1.0, 1.0, 1.0)},
}


@register_pytree
@dataclasses.dataclass(frozen=True, init=False)
class MetallicRoughnessMaterial:
    r"""A metallic-roughness material (glTF 2.0 core plus its PBR extensions).

    All fields are arrays that broadcast against each other (RGB fields have a
    trailing axis of 3). Extensions are off when their switching field is
    ``None`` and then cost nothing: the pytree structure, and so the traced
    program, has no trace of them.

    Shape and dtype are checked at construction; ranges and finiteness are
    checked when the values are concrete (not under ``jit``), raising
    ``ValueError`` that names the field. Under ``jit`` use :func:`check_material`
    with ``jax.experimental.checkify``.

    Attributes:
        base_color: Linear base colour (``baseColorFactor``), in ``[0, 1]``.
        metallic: Metalness in ``[0, 1]``.
        perceptual_roughness: Perceptual roughness in ``[0, 1]``.
        reflectance: Filament's dielectric reflectance in ``[0, 1]``; f0 =
            ``0.16 reflectance^2`` (0.04 at the default 0.5).
        ior: KHR_materials_ior index of refraction in ``[1, inf]``; when set it
            replaces ``reflectance`` (f0 = ``((ior - 1) / (ior + 1))^2``).
        specular_factor: KHR_materials_specular ``specularFactor`` in ``[0, 1]``:
            scales the dielectric f0 and sets the dielectric f90.
        specular_color: KHR_materials_specular ``specularColorFactor`` (>= 0):
            tints the dielectric f0 (``min(f0 * specular_color, 1)``); ``None``
            (the default) is white and keeps the dielectric Fresnel one scalar
            per sample instead of three.
        clearcoat: KHR_materials_clearcoat factor in ``[0, 1]``; ``None`` = off.
        clearcoat_perceptual_roughness: Clearcoat roughness (default 0).
        anisotropy_strength: KHR_materials_anisotropy strength in ``[0, 1]``;
            ``None`` = off (needs ``tangent`` in :func:`evaluate`).
        anisotropy_rotation: Anisotropy direction, radians counter-clockwise from
            the tangent in the tangent plane (default 0).
        sheen_color: KHR_materials_sheen colour in ``[0, 1]``; ``None`` = off.
        sheen_perceptual_roughness: Sheen roughness (default 0).
        diffuse_transmission: KHR_materials_diffuse_transmission factor in
            ``[0, 1]``; ``None`` = off.
        diffuse_transmission_color: Colour of the transmitted diffuse light
            (default white).

    Examples:
        >>> gold = MetallicRoughnessMaterial(
        ...     base_color=[1.0, 0.766, 0.336], metallic=1.0, perceptual_roughness=0.3)
        >>> gold.base_color.shape
        (3,)
    """

    base_color: Float[Array, "*#batch 3"]
    metallic: Float[Array, "*#batch"]
    perceptual_roughness: Float[Array, "*#batch"]
    reflectance: Float[Array, "*#batch"]
    ior: Float[Array, "*#batch"] | None
    specular_factor: Float[Array, "*#batch"]
    specular_color: Float[Array, "*#batch 3"] | None
    clearcoat: Float[Array, "*#batch"] | None
    clearcoat_perceptual_roughness: Float[Array, "*#batch"] | None
    anisotropy_strength: Float[Array, "*#batch"] | None
    anisotropy_rotation: Float[Array, "*#batch"] | None
    sheen_color: Float[Array, "*#batch 3"] | None
    sheen_perceptual_roughness: Float[Array, "*#batch"] | None
    diffuse_transmission: Float[Array, "*#batch"] | None
    diffuse_transmission_color: Float[Array, "*#batch 3"] | None

    def __init__(
        self,
        base_color: Float[ArrayLike, "*#batch 3"] | Sequence[float],
        metallic: Float[ArrayLike, "*#batch"],
        perceptual_roughness: Float[ArrayLike, "*#batch"],
        *,
        reflectance: Float[ArrayLike, "*#batch"] = 0.5,
        ior: Float[ArrayLike, "*#batch"] | None = None,
        specular_factor: Float[ArrayLike, "*#batch"] = 1.0,
        specular_color: Float[ArrayLike, "*#batch 3"] | Sequence[float] | None = None,
        clearcoat: Float[ArrayLike, "*#batch"] | None = None,
        clearcoat_perceptual_roughness: Float[ArrayLike, "*#batch"] | None = None,
        anisotropy_strength: Float[ArrayLike, "*#batch"] | None = None,
        anisotropy_rotation: Float[ArrayLike, "*#batch"] | None = None,
        sheen_color: Float[ArrayLike, "*#batch 3"] | Sequence[float] | None = None,
        sheen_perceptual_roughness: Float[ArrayLike, "*#batch"] | None = None,
        diffuse_transmission: Float[ArrayLike, "*#batch"] | None = None,
        diffuse_transmission_color: Float[ArrayLike, "*#batch 3"]
        | Sequence[float]
        | None = None,
    ) -> None:
        """Fills extension defaults, converts to arrays and validates.

        Args:
            base_color: See the class attributes.
            metallic: See the class attributes.
            perceptual_roughness: See the class attributes.
            reflectance: See the class attributes.
            ior: See the class attributes.
            specular_factor: See the class attributes.
            specular_color: See the class attributes.
            clearcoat: See the class attributes.
            clearcoat_perceptual_roughness: See the class attributes.
            anisotropy_strength: See the class attributes.
            anisotropy_rotation: See the class attributes.
            sheen_color: See the class attributes.
            sheen_perceptual_roughness: See the class attributes.
            diffuse_transmission: See the class attributes.
            diffuse_transmission_color: See the class attributes.
        """
        values = dict(locals())
        for name in _MR_SPECS:
            object.__setattr__(self, name, values[name])
        for switch, companions in _EXTENSION_DEFAULTS.items():
            on = getattr(self, switch) is not None
            for name, default in companions.items():
                if on and getattr(self, name) is None:
                    object.__setattr__(self, name, default)
                elif not on and getattr(self, name) is not None:
                    raise ValueError(
                        f"MetallicRoughnessMaterial.{name} is set but {switch} is "
                        f"None: set {switch} to enable the extension"
                    )
        _validate_fields("MetallicRoughnessMaterial", self, _MR_SPECS)

    @property
    def batch_shape(self) -> tuple[int, ...]:
        """The broadcast batch shape of all fields."""
        return _batch_shape(self, _MR_SPECS)

    def broadcast_to(self, batch_shape: tuple[int, ...]) -> MetallicRoughnessMaterial:
        """Broadcasts every field to ``batch_shape`` (RGB fields keep their 3)."""
        return _broadcast_batch(self, _MR_SPECS, tuple(batch_shape))

    def __getitem__(self, index: Any) -> MetallicRoughnessMaterial:
        """Indexes the batch axes like NumPy (RGB channel axes are kept).

        Fields are first broadcast to :attr:`batch_shape`, so ``index`` may use
        integers, slices, arrays and ``None`` on the batch axes (not ``...``).
        """
        return _index_batch(self, _MR_SPECS, index)


_SG_SPECS = {
    "diffuse": _Spec(True, 0.0, 1.0),
    "specular": _Spec(True, 0.0, 1.0),
    "glossiness": _Spec(False, 0.0, 1.0),
}

# Perceived-brightness weights of the Khronos specular-glossiness converter.
_PERCEIVED_BRIGHTNESS_WEIGHTS = (0.299, 0.587, 0.114)

# The converter divides by metallic and by 1 - metallic where they may be zero; the
# value only matters where the matching lerp weight is nonzero.
_CONVERTER_EPSILON = 1e-6

CONVERSION_METHODS = ("exact", "khronos")


@register_pytree
@dataclasses.dataclass(frozen=True, init=False)
class SpecularGlossinessMaterial:
    r"""A specular-glossiness material (KHR_materials_pbrSpecularGlossiness).

    Its BRDF is ``c_diff / pi + D V F(f0 = specular)``, with the diffuse colour
    ``c_diff = diffuse (1 - max(specular))`` and perceptual roughness
    ``1 - glossiness``. :func:`evaluate` accepts it and evaluates its exact
    metallic-roughness equivalent.

    Attributes:
        diffuse: Linear diffuse colour in ``[0, 1]``.
        specular: Linear specular colour (f0) in ``[0, 1]``.
        glossiness: Glossiness in ``[0, 1]``.

    Examples:
        >>> sg = SpecularGlossinessMaterial(
        ...     diffuse=[0.5, 0.5, 0.5], specular=[0.04, 0.04, 0.04], glossiness=0.7)
        >>> round(float(sg.to_metallic_roughness().perceptual_roughness), 6)
        0.3
    """

    diffuse: Float[Array, "*#batch 3"]
    specular: Float[Array, "*#batch 3"]
    glossiness: Float[Array, "*#batch"]

    def __init__(
        self,
        diffuse: Float[ArrayLike, "*#batch 3"] | Sequence[float],
        specular: Float[ArrayLike, "*#batch 3"] | Sequence[float],
        glossiness: Float[ArrayLike, "*#batch"],
    ) -> None:
        """Converts to arrays and validates.

        Args:
            diffuse: See the class attributes.
            specular: See the class attributes.
            glossiness: See the class attributes.
        """
        object.__setattr__(self, "diffuse", diffuse)
        object.__setattr__(self, "specular", specular)
        object.__setattr__(self, "glossiness", glossiness)
        _validate_fields("SpecularGlossinessMaterial", self, _SG_SPECS)

    @property
    def batch_shape(self) -> tuple[int, ...]:
        """The broadcast batch shape of all fields."""
        return _batch_shape(self, _SG_SPECS)

    def broadcast_to(self, batch_shape: tuple[int, ...]) -> SpecularGlossinessMaterial:
        """Broadcasts every field to ``batch_shape`` (RGB fields keep their 3)."""
        return _broadcast_batch(self, _SG_SPECS, tuple(batch_shape))

    def __getitem__(self, index: Any) -> SpecularGlossinessMaterial:
        """Indexes the batch axes like NumPy (see MetallicRoughnessMaterial)."""
        return _index_batch(self, _SG_SPECS, index)

    def to_metallic_roughness(
        self, *, method: Literal["exact", "khronos"] = "exact"
    ) -> MetallicRoughnessMaterial:
        r"""Converts to a metallic-roughness material.

        ``"exact"`` gives the same BRDF under ``mixing="filament"``: metallic 0,
        ``base_color = diffuse (1 - max(specular))``, ``ior = inf`` (f0 = 1) and
        ``specular_color = specular`` (KHR_materials_specular), as the
        KHR_materials_specular specification recommends. ``"khronos"`` is the
        approximation of the Khronos sample converter for plain glTF without
        extensions: metallic solved from perceived brightness, base colour
        blended from the diffuse and specular estimates; exact only for pure
        dielectrics with f0 = 0.04 and pure metals.

        Args:
            method: ``"exact"`` or ``"khronos"``.

        Returns:
            The metallic-roughness material.

        References:
            Khronos. KHR_materials_specular, section "Conversions". Khronos.
            KHR_materials_pbrSpecularGlossiness, example "convert-between-
            workflows" (three.pbrUtilities.js).
        """
        if method not in CONVERSION_METHODS:
            raise ValueError(
                f"method must be one of {CONVERSION_METHODS}, got {method!r}"
            )
        roughness = 1.0 - self.glossiness
        max_spec = jnp.max(self.specular, axis=-1)
        if method == "exact":
            return MetallicRoughnessMaterial(
                base_color=self.diffuse * (1.0 - max_spec)[..., None],
                metallic=jnp.zeros_like(self.glossiness),
                perceptual_roughness=roughness,
                ior=jnp.full_like(self.glossiness, jnp.inf),
                specular_color=self.specular,
            )
        d = _DEFAULT_DIELECTRIC_F0
        w = jnp.asarray(_PERCEIVED_BRIGHTNESS_WEIGHTS, dtype=self.diffuse.dtype)
        diffuse_b = safe_sqrt(jnp.sum(w * self.diffuse * self.diffuse, axis=-1))
        specular_b = safe_sqrt(jnp.sum(w * self.specular * self.specular, axis=-1))
        one_minus_s = 1.0 - max_spec
        # Solve d m^2 + b m + c = 0 for metallic m (the converter's quadratic).
        b = diffuse_b * one_minus_s / (1.0 - d) + specular_b - 2.0 * d
        c = d - specular_b
        disc = jnp.maximum(b * b - 4.0 * d * c, 0.0)
        metallic = jnp.clip((-b + safe_sqrt(disc)) / (2.0 * d), 0.0, 1.0)
        metallic = jnp.where(specular_b < d, jnp.zeros_like(metallic), metallic)
        from_diffuse = (
            self.diffuse
            * (
                one_minus_s
                / (1.0 - d)
                / jnp.maximum(1.0 - metallic, _CONVERTER_EPSILON)
            )[..., None]
        )
        from_specular = (self.specular - d * (1.0 - metallic)[..., None]) / jnp.maximum(
            metallic, _CONVERTER_EPSILON
        )[..., None]
        t = (metallic * metallic)[..., None]
        base = jnp.clip(from_diffuse + (from_specular - from_diffuse) * t, 0.0, 1.0)
        return MetallicRoughnessMaterial(
            base_color=base, metallic=metallic, perceptual_roughness=roughness
        )


Material = MetallicRoughnessMaterial | SpecularGlossinessMaterial


def check_material(material: Material) -> None:
    """Checks a (possibly traced) material's ranges with ``checkify``.

    Construction checks concrete values eagerly; under ``jit`` the values are
    tracers, so call this inside the jitted function and wrap it with
    ``jax.experimental.checkify.checkify`` to get the error out.

    Args:
        material: The material to check.

    Examples:
        >>> from jax.experimental import checkify
        >>> @jax.jit
        ... def f(r):
        ...     m = MetallicRoughnessMaterial(
        ...         base_color=[0.5, 0.5, 0.5], metallic=0.0, perceptual_roughness=r)
        ...     check_material(m)
        ...     return m.perceptual_roughness
        >>> err, _ = checkify.checkify(f)(1.5)
        >>> "perceptual_roughness" in str(err.get())
        True
    """
    specs = _MR_SPECS if isinstance(material, MetallicRoughnessMaterial) else _SG_SPECS
    cls_name = type(material).__name__
    for name, spec in specs.items():
        value = getattr(material, name)
        if value is None:
            continue
        ok = (value >= spec.low) & (value <= spec.high)
        ok = ok & (~jnp.isnan(value) if spec.allow_inf else jnp.isfinite(value))
        finite = "not NaN" if spec.allow_inf else "finite"
        checkify.check(
            jnp.all(ok),
            f"{cls_name}.{name} must lie in [{spec.low}, {spec.high}] and be {finite}",
        )
