r"""Colour: transfer functions, linear colour spaces and texture decoding.

Conventions: lighting happens in linear Rec.709 RGB (the sRGB primaries and D65
white). Colour textures (base colour, emissive) are sRGB-encoded and are decoded
with :func:`srgb_decode` before use; data textures (normal, roughness, metallic,
occlusion) are not. :func:`decode_texture` with :data:`TEXTURE_ENCODING` is the one
code path that applies this rule. Display output is encoded with
:func:`srgb_encode` after tonemapping; :func:`gamma22_encode` is the pure 2.2 power
law some viewers assume instead, kept apart by name.

The sRGB transfer functions are the exact piecewise curves of IEC 61966-2-1 (not
a pure power law), extended sign-symmetrically outside ``[0, 1]`` so that they
are odd functions defined on the whole real line (wide-gamut and HDR values keep
their sign; display code clamps). The transfer functions, :func:`convert_rgb` and
:func:`luminance` are each one jitted program (compiled once per input shape and
dtype), so an eager call on an image does not compile each of its operations.

Colour spaces (:data:`COLOR_SPACES`) are linear: ``"rec709"`` (linear sRGB),
``"rec2020"``, ``"acescg"`` (ACES AP1), ``"aces2065_1"`` (ACES AP0) and ``"xyz"``
(CIE 1931 XYZ relative to D65, ``Y = 1`` for Rec.709 white). The 3x3 matrices are
not typed by hand: they are computed in NumPy float64 from colour-science's
colourspaces (their published RGB-to-XYZ matrices and white points), adapting the
ACES white (~D60) to D65 with the Bradford transform, and stored in
``jaxpbr/data/color_matrices.json`` (its provenance in
``jaxpbr/data/PROVENANCE.md``; the tests check it against colour-science), which
:func:`conversion_matrix` reads on first use: converting colours does not import
colour-science.
Every from-XYZ matrix is the exact inverse of the to-XYZ one, so conversions
round-trip to float rounding. (For sRGB this differs by up to 4e-5 from the
separately rounded 4-decimal inverse that IEC 61966-2-1 publishes and
colour-science's ``sRGB`` colourspace uses. The published 4-decimal sRGB matrix
also sends Rec.709 white to XYZ 4e-5 away from D65, so white comes out of the other
spaces within ~2e-4 of ``(1, 1, 1)``, not exactly.)
"""

from __future__ import annotations

import functools
import json
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

__all__ = [
    "COLOR_SPACES",
    "SRGB_DECODE_THRESHOLD",
    "SRGB_ENCODE_THRESHOLD",
    "TEXTURE_ENCODING",
    "conversion_matrix",
    "convert_rgb",
    "decode_texture",
    "gamma22_decode",
    "gamma22_encode",
    "luminance",
    "rgb_to_xyz",
    "srgb_decode",
    "srgb_encode",
    "xyz_to_rgb",
]

#: Linear value below which the sRGB encode is the linear segment ``12.92 x``
#: (IEC 61966-2-1:1999, section 5.2).
SRGB_ENCODE_THRESHOLD = 0.0031308

#: Encoded value below which the sRGB decode is the linear segment ``x / 12.92``
#: (IEC 61966-2-1:1999, section 5.2; ``12.92 * 0.0031308 = 0.04045``).
SRGB_DECODE_THRESHOLD = 0.04045

_SRGB_GAMMA = 2.4
_SRGB_SCALE = 1.055
_SRGB_OFFSET = 0.055
_SRGB_LINEAR_SLOPE = 12.92


@jax.jit
def srgb_encode(linear: Float[ArrayLike, "*batch"]) -> Float[Array, "*batch"]:
    r"""sRGB opto-electronic transfer function (linear to encoded), exact.

    .. math:: C' = \begin{cases} 12.92\,C & |C| \le 0.0031308 \\
       \mathrm{sign}(C)\,(1.055\,|C|^{1/2.4} - 0.055) & \text{otherwise}
       \end{cases}

    Domain: any real value (odd extension outside ``[0, 1]``); range the same.
    The gradient is finite everywhere: ``12.92`` on the linear segment (so at 0).

    Args:
        linear: Linear-light values, any shape (elementwise).

    Returns:
        sRGB-encoded values of the same shape and dtype.

    References:
        IEC 61966-2-1:1999. "Multimedia systems and equipment - Colour measurement
        and management - Part 2-1: Default RGB colour space - sRGB", section 5.2.

    Examples:
        >>> round(float(srgb_encode(0.5)), 6)
        0.735357
    """
    x = jnp.asarray(linear)
    a = jnp.abs(x)
    power = a > SRGB_ENCODE_THRESHOLD
    # Double-where: the power branch only sees values where its gradient is finite.
    a_safe = jnp.where(power, a, jnp.ones_like(a))
    curve = _SRGB_SCALE * jnp.power(a_safe, 1.0 / _SRGB_GAMMA) - _SRGB_OFFSET
    return jnp.where(power, jnp.sign(x) * curve, _SRGB_LINEAR_SLOPE * x)


@jax.jit
def srgb_decode(encoded: Float[ArrayLike, "*batch"]) -> Float[Array, "*batch"]:
    r"""sRGB electro-optical transfer function (encoded to linear), exact.

    .. math:: C = \begin{cases} C' / 12.92 & |C'| \le 0.04045 \\
       \mathrm{sign}(C')\left(\frac{|C'| + 0.055}{1.055}\right)^{2.4} &
       \text{otherwise} \end{cases}

    Domain: any real value (odd extension outside ``[0, 1]``). Inverse of
    :func:`srgb_encode` to float rounding.

    Args:
        encoded: sRGB-encoded values, any shape (elementwise).

    Returns:
        Linear-light values of the same shape and dtype.

    References:
        IEC 61966-2-1:1999, section 5.2.

    Examples:
        >>> round(float(srgb_decode(0.5)), 6)
        0.214041
    """
    x = jnp.asarray(encoded)
    a = jnp.abs(x)
    power = a > SRGB_DECODE_THRESHOLD
    a_safe = jnp.where(power, a, jnp.ones_like(a))
    curve = jnp.power((a_safe + _SRGB_OFFSET) / _SRGB_SCALE, _SRGB_GAMMA)
    return jnp.where(power, jnp.sign(x) * curve, x / _SRGB_LINEAR_SLOPE)


# --------------------------------------------------------------------------------------
# Pure power-law gamma

#: Exponent of the pure power law that many image viewers and displays apply
#: instead of the piecewise sRGB curve: the CRT reference display gamma of the
#: original sRGB proposal (Stokes et al. 1996). It differs from sRGB most near black.
_GAMMA22 = 2.2


def _odd_power(x: Array, exponent: float) -> Array:
    """``sign(x) |x|**exponent``, with value and gradient 0 at ``x = 0``."""
    a = jnp.abs(x)
    nonzero = a > 0
    # Double-where: |x|**p for p < 1 has an infinite derivative at 0.
    a_safe = jnp.where(nonzero, a, jnp.ones_like(a))
    curve = jnp.power(a_safe, exponent)
    return jnp.where(nonzero, jnp.sign(x) * curve, jnp.zeros_like(x))


@jax.jit
def gamma22_encode(linear: Float[ArrayLike, "*batch"]) -> Float[Array, "*batch"]:
    r"""Pure 2.2 power-law encoding (linear to encoded); not the sRGB curve.

    .. math:: C' = \mathrm{sign}(C)\,|C|^{1/2.2}

    Domain: any real value (odd extension, as :func:`srgb_encode`). Use it only to
    match a viewer that assumes a pure power law; the display transfer function of
    jaxpbr is :func:`srgb_encode`.

    Gradient contract: finite everywhere. At exactly ``0`` it is ``0`` (the true
    one-sided derivative is infinite); just above zero it is large but finite.

    Args:
        linear: Linear-light values, any shape (elementwise).

    Returns:
        Encoded values of the same shape and dtype.

    References:
        Stokes, Anderson, Chandrasekar, Motta. "A Standard Default Color Space for
        the Internet - sRGB", version 1.10, 1996 (the 2.2 reference display gamma).
        https://www.w3.org/Graphics/Color/sRGB.html

    Examples:
        >>> round(float(gamma22_encode(0.5)), 6)
        0.72974
    """
    return _odd_power(jnp.asarray(linear), 1.0 / _GAMMA22)


@jax.jit
def gamma22_decode(encoded: Float[ArrayLike, "*batch"]) -> Float[Array, "*batch"]:
    r"""Pure 2.2 power-law decoding (encoded to linear); not the sRGB curve.

    .. math:: C = \mathrm{sign}(C')\,|C'|^{2.2}

    Inverse of :func:`gamma22_encode`. Gradient finite everywhere (``0`` at ``0``).

    Args:
        encoded: Encoded values, any shape (elementwise).

    Returns:
        Linear-light values of the same shape and dtype.

    References:
        Stokes, Anderson, Chandrasekar, Motta. "A Standard Default Color Space for
        the Internet - sRGB", version 1.10, 1996.
        https://www.w3.org/Graphics/Color/sRGB.html

    Examples:
        >>> round(float(gamma22_decode(0.5)), 6)
        0.217638
    """
    return _odd_power(jnp.asarray(encoded), _GAMMA22)


# --------------------------------------------------------------------------------------
# Linear colour spaces

#: Linear colour spaces by jaxpbr name, each mapped to the colour-science
#: (``colour.RGB_COLOURSPACES``) colourspace its primaries and white point come
#: from; ``"xyz"`` is CIE 1931 XYZ relative to D65 (the white of Rec.709).
COLOR_SPACES: dict[str, str] = {
    "rec709": "sRGB",
    "rec2020": "ITU-R BT.2020",
    "acescg": "ACEScg",
    "aces2065_1": "ACES2065-1",
    "xyz": "CIE XYZ",
}

# The colourspace whose white point (D65) the XYZ space of jaxpbr is relative to.
_REFERENCE_COLOURSPACE = "sRGB"
# The chromatic adaptation used between different white points (ACES ~D60 and D65),
# as in the ACES documentation and colour-science's own examples.
_CHROMATIC_ADAPTATION = "Bradford"


def _check_space(name: str) -> None:
    if name not in COLOR_SPACES:
        valid = ", ".join(sorted(COLOR_SPACES))
        raise ValueError(f"unknown colour space {name!r}; valid names: {valid}")


# The to-XYZ matrices of every space but "xyz", as colour-science computes them
# (below), stored with full float64 precision: reading them takes microseconds,
# importing colour-science about a second, on every first conversion of a process.
# Remade by `python scripts/write_color_matrices.py`;
# tests/test_color_table.py checks that the file equals colour-science's
# matrices bit for bit.
_MATRIX_TABLE = Path(__file__).resolve().parent / "data" / "color_matrices.json"


def _colour_science_to_xyz(space: str) -> np.ndarray:
    """The float64 matrix from ``space`` to D65-relative XYZ, from colour-science."""
    # Imported here, not at module level: colour-science is slow to import and
    # importing jaxpbr must stay fast and free of side effects.
    import colour

    source = colour.RGB_COLOURSPACES[COLOR_SPACES[space]]
    reference = colour.RGB_COLOURSPACES[_REFERENCE_COLOURSPACE]
    matrix = np.array(source.matrix_RGB_to_XYZ, dtype=np.float64)  # A copy.
    if not np.array_equal(source.whitepoint, reference.whitepoint):
        cat = colour.adaptation.matrix_chromatic_adaptation_VonKries(
            colour.xy_to_XYZ(source.whitepoint),
            colour.xy_to_XYZ(reference.whitepoint),
            transform=_CHROMATIC_ADAPTATION,
        )
        matrix = np.asarray(cat, dtype=np.float64) @ matrix
    return matrix


@functools.cache
def _to_xyz(space: str) -> np.ndarray:
    """The float64 matrix from ``space`` to D65-relative XYZ (colour-science's)."""
    if space == "xyz":
        matrix = np.eye(3)
    else:
        with open(_MATRIX_TABLE) as f:
            matrix = np.array(json.load(f)["to_xyz"][space], dtype=np.float64)
    matrix.setflags(write=False)  # Cached and shared: callers must not mutate it.
    return matrix


@functools.cache
def _matrix(source: str, target: str) -> np.ndarray:
    matrix = np.linalg.inv(_to_xyz(target)) @ _to_xyz(source)
    matrix.setflags(write=False)  # Cached and shared: callers must not mutate it.
    return matrix


def conversion_matrix(*, source: str, target: str) -> Float[np.ndarray, "3 3"]:
    r"""The float64 3x3 matrix that converts linear ``source`` RGB to ``target``.

    .. math:: M = M_{target \to XYZ}^{-1}\; A_{w_s \to D65}\; M_{source \to XYZ}

    where :math:`M_{\cdot \to XYZ}` is the normalised primary matrix of a
    colourspace and :math:`A` the Bradford chromatic adaptation from its white
    point to D65 (identity when the white points agree), both from colour-science.
    Converted column vectors are ``M @ rgb``. Computed on first use, then cached.

    Args:
        source: Name of the input space, a key of :data:`COLOR_SPACES`.
        target: Name of the output space, a key of :data:`COLOR_SPACES`.

    Returns:
        A read-only NumPy float64 array of shape ``(3, 3)``.

    Raises:
        ValueError: If a name is not a key of :data:`COLOR_SPACES`.

    References:
        Mansencal, Parsons, et al. "Colour" (colour-science), 0.4.x,
        https://www.colour-science.org, for the colourspace data;
        Lam, K. M. "Metamerism and Colour Constancy", PhD thesis, University of
        Bradford, 1985 (the Bradford transform); S-2014-004 "ACEScg" and
        SMPTE ST 2065-1:2012 (ACES AP1 and AP0 primaries); ITU-R BT.709-6 and
        BT.2020-2.

    Examples:
        >>> m = conversion_matrix(source="rec709", target="acescg")
        >>> round(float(m[0, 0]), 6)
        0.613132
    """
    _check_space(source)
    _check_space(target)
    return _matrix(source, target)


def _apply_matrix(matrix: np.ndarray, x: Any) -> Array:
    # Component-wise products with Python-float coefficients: weakly typed, so the
    # result keeps the input's dtype, and XLA fuses them (see jaxpbr/_math.py).
    x = jnp.asarray(x)
    r, g, b = x[..., 0], x[..., 1], x[..., 2]
    rows = [
        float(matrix[i, 0]) * r + float(matrix[i, 1]) * g + float(matrix[i, 2]) * b
        for i in range(3)
    ]
    return jnp.stack(rows, axis=-1)


@functools.partial(jax.jit, static_argnames=("source", "target"))
def convert_rgb(
    rgb: Float[ArrayLike, "*batch 3"],
    *,
    source: str = "rec709",
    target: str = "acescg",
) -> Float[Array, "*batch 3"]:
    r"""Convert linear tristimulus values between the spaces of :data:`COLOR_SPACES`.

    .. math:: c_{target} = M\,c_{source}

    with :math:`M` from :func:`conversion_matrix`. Linear (no transfer function):
    decode sRGB-encoded data first. Gradient: the constant matrix, everywhere.

    Args:
        rgb: Linear values in ``source``, channels on the last axis.
        source: Input space name (default linear Rec.709, jaxpbr's lighting space).
        target: Output space name (default ACEScg).

    Returns:
        Linear values in ``target``, same shape and dtype.

    Raises:
        ValueError: If a name is not a key of :data:`COLOR_SPACES`, or the last
            axis of ``rgb`` is not 3.

    References:
        See :func:`conversion_matrix`.

    Examples:
        >>> c = convert_rgb(jnp.array([1.0, 0.0, 0.0]), target="rec2020")
        >>> [round(float(v), 4) for v in c]
        [0.6274, 0.0691, 0.0164]
    """
    matrix = conversion_matrix(source=source, target=target)
    rgb = _three_channels(rgb, "rgb")
    if source == target:
        return rgb
    return _apply_matrix(matrix, rgb)


def _three_channels(x: ArrayLike, name: str) -> Array:
    """``x`` as an array with 3 channels on its last axis, or a ValueError."""
    x = jnp.asarray(x)
    if x.ndim < 1 or x.shape[-1] != 3:
        raise ValueError(f"{name} must have 3 channels on its last axis, got {x.shape}")
    return x


def rgb_to_xyz(
    rgb: Float[ArrayLike, "*batch 3"], *, source: str = "rec709"
) -> Float[Array, "*batch 3"]:
    r"""Convert linear RGB to CIE 1931 XYZ relative to D65.

    .. math:: (X, Y, Z)^T = A_{w_s \to D65}\,M_{source \to XYZ}\,c

    The same as :func:`convert_rgb` with ``target="xyz"``.

    Args:
        rgb: Linear values in ``source``.
        source: Input space name, a key of :data:`COLOR_SPACES`.

    Returns:
        XYZ values, same shape and dtype; ``Y`` is relative luminance.

    References:
        See :func:`conversion_matrix`.

    Examples:
        >>> [round(float(v), 4) for v in rgb_to_xyz(jnp.ones(3))]
        [0.9505, 1.0, 1.089]
    """
    return convert_rgb(rgb, source=source, target="xyz")


def xyz_to_rgb(
    xyz: Float[ArrayLike, "*batch 3"], *, target: str = "rec709"
) -> Float[Array, "*batch 3"]:
    r"""Convert CIE 1931 XYZ (relative to D65) to linear RGB.

    .. math:: c = M_{target \to XYZ}^{-1}\,A_{D65 \to w_t}\,(X, Y, Z)^T

    The same as :func:`convert_rgb` with ``source="xyz"``; inverse of
    :func:`rgb_to_xyz`.

    Args:
        xyz: XYZ values relative to D65.
        target: Output space name, a key of :data:`COLOR_SPACES`.

    Returns:
        Linear values in ``target``, same shape and dtype.

    References:
        See :func:`conversion_matrix`.

    Examples:
        >>> white = jnp.array([0.95045593, 1.0, 1.08905775])  # D65, Y = 1
        >>> [round(float(v), 4) for v in xyz_to_rgb(white, target="acescg")]
        [1.0, 1.0, 1.0]
    """
    return convert_rgb(_three_channels(xyz, "xyz"), source="xyz", target=target)


@jax.jit
def luminance(rgb: Float[ArrayLike, "*batch 3"]) -> Float[Array, "*batch"]:
    r"""Relative luminance ``Y`` of linear Rec.709 RGB.

    .. math:: Y = 0.2126\,R + 0.7152\,G + 0.0722\,B

    The weights are the ``Y`` row of colour-science's sRGB RGB-to-XYZ matrix (the
    ITU-R BT.709 primaries with D65 white); white ``(1, 1, 1)`` has ``Y = 1``.

    Args:
        rgb: Linear Rec.709 values, channels on the last axis.

    Returns:
        Luminance, the input's shape without its last axis, same dtype.

    Raises:
        ValueError: If the last axis of ``rgb`` is not 3.

    References:
        ITU-R BT.709-6, "Parameter values for the HDTV standards for production and
        international programme exchange", 2015; IEC 61966-2-1:1999.

    Examples:
        >>> round(float(luminance(jnp.array([0.0, 1.0, 0.0]))), 6)
        0.7152
    """
    weights = _to_xyz("rec709")[1]
    x = _three_channels(rgb, "rgb")
    return (
        float(weights[0]) * x[..., 0]
        + float(weights[1]) * x[..., 1]
        + float(weights[2]) * x[..., 2]
    )


# --------------------------------------------------------------------------------------
# Textures

#: How each glTF 2.0 material texture is encoded: ``"srgb"`` (colour, decoded with
#: :func:`srgb_decode` on its RGB channels) or ``"linear"`` (data, used as stored).
#: glTF 2.0 section 3.9: base colour and emissive textures "MUST" be sRGB-encoded;
#: normal, metallic-roughness and occlusion textures are linear.
TEXTURE_ENCODING: dict[str, str] = {
    "base_color": "srgb",
    "emissive": "srgb",
    "normal": "linear",
    "metallic_roughness": "linear",
    "occlusion": "linear",
}


def decode_texture(
    values: Float[ArrayLike, "*batch channels"], *, semantic: str
) -> Float[Array, "*batch channels"]:
    r"""Decode texture texels to linear values according to their role.

    .. math:: c = \begin{cases} \mathrm{srgb\_decode}(c') & \text{RGB of an
       sRGB texture} \\ c' & \text{alpha, and every channel of a data texture}
       \end{cases}

    This is the one place where jaxpbr decides which textures are colour
    (:data:`TEXTURE_ENCODING`); the rasteriser's texture path reuses it. Texels
    are floats in ``[0, 1]`` (divide 8-bit data by 255 first). Gradient: that of
    :func:`srgb_decode` on decoded channels, identity elsewhere.

    Args:
        values: Texels, channels on the last axis. sRGB-encoded textures need 3
            (RGB) or 4 (RGBA; alpha is linear and passes through) channels; data
            textures may have any number.
        semantic: The texture's role, a key of :data:`TEXTURE_ENCODING`.

    Returns:
        Linear texel values, same shape and dtype.

    Raises:
        ValueError: For an unknown ``semantic``, or an sRGB texture whose last
            axis is not 3 or 4.

    References:
        The Khronos Group. "glTF 2.0 Specification", version 2.0.1, 2021, section
        3.9 "Materials". https://registry.khronos.org/glTF/specs/2.0/glTF-2.0.html

    Examples:
        >>> texel = jnp.array([0.5, 0.5, 0.5, 0.5])
        >>> [round(float(v), 6) for v in decode_texture(texel, semantic="base_color")]
        [0.214041, 0.214041, 0.214041, 0.5]
    """
    if semantic not in TEXTURE_ENCODING:
        valid = ", ".join(sorted(TEXTURE_ENCODING))
        raise ValueError(f"unknown texture semantic {semantic!r}; valid names: {valid}")
    x = jnp.asarray(values)
    if TEXTURE_ENCODING[semantic] == "linear":
        return x
    channels = x.shape[-1] if x.ndim else None
    if channels not in (3, 4):
        raise ValueError(
            f"values of an sRGB-encoded {semantic!r} texture must have 3 (RGB) or 4 "
            f"(RGBA) channels on the last axis; got shape {x.shape}"
        )
    rgb = srgb_decode(x[..., :3])
    if channels == 3:
        return rgb
    return jnp.concatenate([rgb, x[..., 3:]], axis=-1)
