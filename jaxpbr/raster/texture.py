r"""Textures: mip chains, filtered sampling, texture transforms and normal mapping.

**Texture coordinates** are glTF 2.0's (section 3.7.2.1): :math:`(u, v) = (0, 0)`
is the top-left corner of the image (row 0, column 0, as :func:`jaxpbr.io.read_image`
returns it), :math:`u` grows to the right and :math:`v` downwards, and the image
spans :math:`[0, 1]^2`. Texel :math:`(i, j)` (column, row) of a ``(height,
width)`` level has its centre at :math:`((i + \tfrac12)/W, (j + \tfrac12)/H)`.

**Sampling** follows the OpenGL 4.6 specification, section 8.14, which glTF's
samplers refer to: ``"nearest"`` takes the texel containing :math:`(uW, vH)`;
``"linear"`` blends the four texels around :math:`(uW - \tfrac12, vH - \tfrac12)`
bilinearly; out-of-range texel indices are mapped back by the wrap mode
(:data:`WRAP_MODES`). A mip level is chosen from the scale factor

.. math::

    \rho = \max\left(\sqrt{(u_x W)^2 + (v_x H)^2},\;
    \sqrt{(u_y W)^2 + (v_y H)^2}\right),\qquad \lambda = \log_2 \rho,

with :math:`u_x = \partial u / \partial x` etc. the screen-space derivatives
(:func:`jaxpbr.raster.interpolate` gives them). :math:`\lambda \le 0` is
magnification (``mag_filter`` on level 0), otherwise minification (``filter``
within a level and ``mip_filter`` between levels: ``"linear"`` blends levels
:math:`\lfloor\lambda\rfloor` and :math:`\lfloor\lambda\rfloor + 1`, i.e.
trilinear filtering).

**Colour.** :func:`texture` filters the values it is given. Colour textures (base
colour, emissive) must be decoded to linear *before* filtering, once:
:func:`build_mips` with ``semantic=...`` calls :func:`jaxpbr.color.decode_texture`
(the one code path deciding which textures are sRGB) on level 0 and box-filters
the linear values, as a GPU's sRGB texture formats do.

**Tangent frames** are glTF's: a tangent :math:`(t, w)` has :math:`t` along
:math:`+u` and the bitangent is :math:`b = w\,(n \times t)`, :math:`w = \pm 1`,
which points *up* the image (towards decreasing :math:`v`), so that a tangent-space
normal :math:`(x, y, z)` from a normal map is :math:`x\,t + y\,b + z\,n` with
OpenGL's "+Y up" normal maps (glTF 2.0 section 3.9.3).

References:
    Segal, Akeley. "The OpenGL Graphics System: A Specification (Version 4.6
    Core Profile)", Khronos, 2019, section 8.14 (texture minification),
    8.14.2 (coordinate wrapping), 8.14.4 (mipmapping).
    https://registry.khronos.org/OpenGL/specs/gl/glspec46.core.pdf

    The Khronos Group. "glTF 2.0 Specification", version 2.0.1, 2021, sections
    3.7.2.1 (texture coordinates), 3.8 (samplers), 3.9.3 (normal textures).
    https://registry.khronos.org/glTF/specs/2.0/glTF-2.0.html

    The Khronos Group. "KHR_texture_transform" glTF extension, 2018.
    https://github.com/KhronosGroup/glTF/tree/main/extensions/2.0/Khronos/KHR_texture_transform

    Mikkelsen. "Simulation of Wrinkled Surfaces Revisited". MSc thesis,
    University of Copenhagen, 2008 (MikkTSpace).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from jaxpbr import _math, color

__all__ = [
    "FILTERS",
    "MIP_FILTERS",
    "WRAP_MODES",
    "MipChain",
    "apply_normal_map",
    "build_mips",
    "generate_tangents",
    "texture",
    "texture_transform_matrix",
]


# --------------------------------------------------------------------------------------
# Wrap modes (OpenGL 4.6 section 8.14.2, on integer texel indices)


def _wrap_repeat(i: Array, size: Array) -> Array:
    # REPEAT: i mod size (jnp.mod takes the sign of the divisor, so it is >= 0).
    return jnp.mod(i, size)


def _wrap_mirrored_repeat(i: Array, size: Array) -> Array:
    # MIRRORED_REPEAT: period 2 size, the second half reversed, so texel -1 is
    # texel 0 and texel size is texel size - 1 (mirror(a) of the specification).
    m = jnp.mod(i, 2 * size)
    return jnp.where(m < size, m, 2 * size - 1 - m)


def _wrap_clamp_to_edge(i: Array, size: Array) -> Array:
    # CLAMP_TO_EDGE: the edge texel outside [0, size).
    return jnp.clip(i, 0, size - 1)


#: Wrap modes by name (glTF ``REPEAT`` 10497, ``MIRRORED_REPEAT`` 33648,
#: ``CLAMP_TO_EDGE`` 33071), each a function of an integer texel index and the
#: level's size returning an index in ``[0, size)``.
WRAP_MODES: dict[str, Callable[[Array, Array], Array]] = {
    "repeat": _wrap_repeat,
    "mirrored_repeat": _wrap_mirrored_repeat,
    "clamp_to_edge": _wrap_clamp_to_edge,
}

#: Filters within one mip level (glTF ``NEAREST`` 9728, ``LINEAR`` 9729).
FILTERS = ("nearest", "linear")

#: Filters between mip levels: ``"none"`` uses level 0 only, ``"nearest"`` the
#: nearest level, ``"linear"`` blends the two nearest (trilinear with ``filter=
#: "linear"``).
MIP_FILTERS = ("none", "nearest", "linear")

# Texel coordinates are clipped to +-2^24 before the integer conversion: beyond it
# float32 has no fractional bits left (so filtering is meaningless) and int32 would
# overflow for |uv| * size > 2^31.
_MAX_TEXEL_COORDINATE = float(2**24)

# Squared scale factor rho^2 below which the derivatives are treated as zero (a
# constant texture coordinate): lambda = -inf, magnification. Far below any rho^2
# of a real footprint ((1/4096 texel per pixel)^2 = 6e-8) and far above float32's
# smallest normal number, so log2 is finite where it is evaluated.
_TINY_RHO_SQUARED = 1e-20


# --------------------------------------------------------------------------------------
# Mip chains


@dataclasses.dataclass(frozen=True)
class MipChain:
    """A mip chain, every level's texels in one flat array (a pytree).

    Level ``k`` is ``texels[offset_k : offset_k + h_k * w_k]`` reshaped to ``(h_k,
    w_k, channels)``, row-major, levels in order; the flat layout lets
    :func:`texture` fetch from a per-pixel level with one gather. Build it with
    :func:`build_mips` (once, then keep it); a single image is a chain of one
    level.

    Attributes:
        texels: All texels of all levels, level 0 first.
        shapes: ``(height, width)`` of each level (static pytree metadata).
    """

    texels: Float[Array, "num_texels channels"]
    shapes: tuple[tuple[int, int], ...]

    @property
    def num_levels(self) -> int:
        """The number of levels."""
        return len(self.shapes)

    @property
    def offsets(self) -> tuple[int, ...]:
        """Index of each level's first texel in :attr:`texels`."""
        sizes = [h * w for h, w in self.shapes]
        return tuple(int(s) for s in np.cumsum([0, *sizes[:-1]]))

    def level(self, index: int) -> Float[Array, "height width channels"]:
        """Level ``index`` as a ``(height, width, channels)`` image.

        Args:
            index: The level, 0 for the full resolution.

        Returns:
            The level's texels.
        """
        h, w = self.shapes[index]
        start = self.offsets[index]
        return self.texels[start : start + h * w].reshape(h, w, -1)


_math.register_pytree(MipChain, static=("shapes",))


def _area_matrix(n: int, m: int) -> np.ndarray:
    """(m, n) weights of the box (area-averaging) resampling of n texels to m."""
    edges_out = np.arange(m + 1) * (n / m)
    lo = np.maximum(edges_out[:-1, None], np.arange(n)[None, :])
    hi = np.minimum(edges_out[1:, None], np.arange(n)[None, :] + 1.0)
    return np.maximum(hi - lo, 0.0) * (m / n)


def _downsample_axis(x: Array, axis: int) -> Array:
    n = x.shape[axis]
    if n == 1:
        return x
    if n % 2 == 0:
        shape = list(x.shape)
        shape[axis : axis + 1] = [n // 2, 2]
        return x.reshape(shape).mean(axis=axis + 1)
    # Odd size: the exact box filter over the footprint of each output texel
    # (n / floor(n/2) input texels, partial texels weighted by their overlap), so
    # that the mean is preserved for every size, not only powers of two.
    a = jnp.asarray(_area_matrix(n, n // 2), x.dtype)
    return jnp.moveaxis(jnp.tensordot(a, jnp.moveaxis(x, axis, 0), axes=1), 0, axis)


def build_mips(
    image: Float[ArrayLike, "height width channels"],
    *,
    semantic: str | None = None,
    num_levels: int | None = None,
) -> MipChain:
    r"""Mip chain of an image by repeated 2x2 box filtering (to 1 x 1).

    Level :math:`k + 1` has size :math:`\max(1, \lfloor h_k / 2 \rfloor) \times
    \max(1, \lfloor w_k / 2 \rfloor)` (OpenGL 4.6 section 8.14.4) and each texel is
    the mean of the level-:math:`k` texels under it,

    .. math:: c_{k+1}[j, i] = \tfrac14 \sum_{a, b \in \{0, 1\}} c_k[2j + a, 2i + b]

    for even sizes; an odd size uses the exact box (area) filter over the output
    texel's footprint, so every level has the mean of level 0. Filtering happens
    on linear values: a colour texture is decoded first.

    Gradient contract: linear in the texels (every level is a fixed weighted sum
    of level-0 texels), so gradients flow to ``image``.

    Args:
        image: Level 0, ``(height, width, channels)``.
        semantic: The texture's role, a key of
            :data:`jaxpbr.color.TEXTURE_ENCODING` (``"base_color"``,
            ``"emissive"``, ...): decodes sRGB textures with
            :func:`jaxpbr.color.decode_texture` before filtering. ``None`` takes
            the values as linear.
        num_levels: How many levels to keep (at least 1); ``None`` builds the
            full chain down to 1 x 1.

    Returns:
        The chain, level 0 first.

    Raises:
        ValueError: If ``image`` is not 3-dimensional or empty, or
            ``num_levels`` is below 1.

    References:
        Williams. "Pyramidal parametrics". SIGGRAPH 1983.
        https://doi.org/10.1145/964967.801126

    Examples:
        >>> import jax.numpy as jnp
        >>> mips = build_mips(jnp.arange(16.0).reshape(4, 4, 1))
        >>> mips.shapes, mips.level(1)[..., 0].tolist(), mips.level(2).tolist()
        (((4, 4), (2, 2), (1, 1)), [[2.5, 4.5], [10.5, 12.5]], [[[7.5]]])
    """
    x = jnp.asarray(image)
    if x.ndim != 3 or x.shape[0] == 0 or x.shape[1] == 0:
        raise ValueError(
            f"image must be (height, width, channels) with height, width >= 1, got "
            f"shape {x.shape}"
        )
    if num_levels is not None and num_levels < 1:
        raise ValueError(f"num_levels must be >= 1 or None, got {num_levels}")
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    if semantic is not None:
        x = color.decode_texture(x, semantic=semantic)
    levels = [x]
    while levels[-1].shape[:2] != (1, 1) and (
        num_levels is None or len(levels) < num_levels
    ):
        levels.append(_downsample_axis(_downsample_axis(levels[-1], 0), 1))
    channels = x.shape[-1]
    texels = jnp.concatenate([lv.reshape(-1, channels) for lv in levels], axis=0)
    shapes = tuple((int(lv.shape[0]), int(lv.shape[1])) for lv in levels)
    chain = object.__new__(MipChain)
    object.__setattr__(chain, "texels", texels)
    object.__setattr__(chain, "shapes", shapes)
    return chain


# --------------------------------------------------------------------------------------
# KHR_texture_transform


def texture_transform_matrix(
    *,
    offset: Float[ArrayLike, "*#batch 2"] | Sequence[float] = (0.0, 0.0),
    rotation: Float[ArrayLike, "*#batch"] = 0.0,
    scale: Float[ArrayLike, "*#batch 2"] | Sequence[float] = (1.0, 1.0),
) -> Float[Array, "*batch 3 3"]:
    r"""KHR_texture_transform's matrix :math:`M = T R S`, acting on :math:`(u, v, 1)`.

    .. math::

        M = \begin{pmatrix} 1 & 0 & o_u \\ 0 & 1 & o_v \\ 0 & 0 & 1 \end{pmatrix}
            \begin{pmatrix} \cos r & \sin r & 0 \\ -\sin r & \cos r & 0 \\
            0 & 0 & 1 \end{pmatrix}
            \begin{pmatrix} s_u & 0 & 0 \\ 0 & s_v & 0 \\ 0 & 0 & 1 \end{pmatrix}

    (the extension's definition: the rotation is counter-clockwise in UV space
    with :math:`v` pointing down). Pass it as ``transform`` to :func:`texture`.

    Args:
        offset: UV offset :math:`(o_u, o_v)`.
        rotation: Rotation :math:`r`, radians.
        scale: UV scale :math:`(s_u, s_v)`.

    Returns:
        The 3x3 matrix.

    References:
        The Khronos Group. "KHR_texture_transform" glTF extension, 2018.
        https://github.com/KhronosGroup/glTF/tree/main/extensions/2.0/Khronos/KHR_texture_transform

    Examples:
        >>> m = texture_transform_matrix(offset=(0.5, 0.0), scale=(2.0, 2.0))
        >>> m.tolist()
        [[2.0, 0.0, 0.5], [0.0, 2.0, 0.0], [0.0, 0.0, 1.0]]
    """
    o = jnp.asarray(offset, dtype=jnp.result_type(float))
    r = jnp.asarray(rotation, dtype=o.dtype)
    s = jnp.asarray(scale, dtype=o.dtype)
    batch = jnp.broadcast_shapes(o.shape[:-1], r.shape, s.shape[:-1])
    o = jnp.broadcast_to(o, (*batch, 2))
    s = jnp.broadcast_to(s, (*batch, 2))
    c, sn = jnp.broadcast_to(jnp.cos(r), batch), jnp.broadcast_to(jnp.sin(r), batch)
    zero, one = jnp.zeros_like(c), jnp.ones_like(c)
    rows = [
        [c * s[..., 0], sn * s[..., 1], o[..., 0]],
        [-sn * s[..., 0], c * s[..., 1], o[..., 1]],
        [zero, zero, one],
    ]
    return jnp.stack([jnp.stack(row, axis=-1) for row in rows], axis=-2)


# --------------------------------------------------------------------------------------
# Sampling


def _check_choice(name: str, value: str, valid: tuple[str, ...] | list[str]) -> None:
    if value not in valid:
        raise ValueError(
            f"unknown {name} {value!r}; valid names: {', '.join(sorted(valid))}"
        )


def _sample_levels(
    chain: MipChain, wrap: tuple[str, str], levels: Array, uv: Array, filter_name: str
) -> Array:
    """Nearest or bilinear lookups in per-sample levels, in one gather.

    ``levels`` is int32 ``(*batch, L)`` (one or two levels per sample), ``uv`` is
    ``(*batch, 2)``; returns ``(*batch, L, channels)``.
    """
    # One gather for all corners of all levels keeps the traced program small
    # (compilation, not execution, dominates the cost of a lookup on CPU).
    heights = jnp.asarray([h for h, _ in chain.shapes], jnp.int32)[levels]
    widths = jnp.asarray([w for _, w in chain.shapes], jnp.int32)[levels]
    offsets = jnp.asarray(chain.offsets, jnp.int32)[levels]
    wrap_u, wrap_v = WRAP_MODES[wrap[0]], WRAP_MODES[wrap[1]]
    limit = _MAX_TEXEL_COORDINATE
    x = jnp.clip(uv[..., 0:1] * widths.astype(uv.dtype), -limit, limit)
    y = jnp.clip(uv[..., 1:2] * heights.astype(uv.dtype), -limit, limit)

    def fetch(ix: Array, iy: Array) -> Array:
        # ix, iy: (*batch, L, K) texel indices -> (*batch, L, K, channels).
        w, h = widths[..., None], heights[..., None]
        flat = offsets[..., None] + wrap_v(iy, h) * w + wrap_u(ix, w)
        return chain.texels[flat]

    if filter_name == "nearest":
        ix = jnp.floor(x).astype(jnp.int32)[..., None]
        iy = jnp.floor(y).astype(jnp.int32)[..., None]
        return fetch(ix, iy)[..., 0, :]
    # Bilinear: the four texel centres around (x - 1/2, y - 1/2); the weights are
    # the fractional parts, whose gradient w.r.t. uv is the texture's slope
    # (floor has zero derivative).
    xs, ys = x - 0.5, y - 0.5
    x0, y0 = jnp.floor(xs), jnp.floor(ys)
    fx, fy = (xs - x0)[..., None], (ys - y0)[..., None]
    ix, iy = x0.astype(jnp.int32)[..., None], y0.astype(jnp.int32)[..., None]
    corner = (*ix.shape[:-1], 4)
    dx = jnp.broadcast_to(jnp.asarray([0, 1, 0, 1], jnp.int32), corner)
    dy = jnp.broadcast_to(jnp.asarray([0, 0, 1, 1], jnp.int32), corner)
    t = fetch(ix + dx, iy + dy)
    t00, t10, t01, t11 = t[..., 0, :], t[..., 1, :], t[..., 2, :], t[..., 3, :]
    top = t00 + fx * (t10 - t00)
    bottom = t01 + fx * (t11 - t01)
    return top + fy * (bottom - top)


def _lod(chain: MipChain, du: Array, dv: Array) -> Array:
    """Unclamped level of detail lambda = log2(rho), -inf-like for zero rho."""
    h0, w0 = chain.shapes[0]
    rx2 = (du[..., 0] * w0) ** 2 + (du[..., 1] * h0) ** 2
    ry2 = (dv[..., 0] * w0) ** 2 + (dv[..., 1] * h0) ** 2
    rho2 = jnp.maximum(rx2, ry2)
    ok = rho2 > _TINY_RHO_SQUARED
    safe = jnp.where(ok, rho2, jnp.ones_like(rho2))
    # lambda = log2(sqrt(rho^2)); where rho ~ 0, a value below every level (-1).
    return jnp.where(ok, 0.5 * jnp.log2(safe), -jnp.ones_like(rho2))


def texture(
    image_or_mips: Float[ArrayLike, "height width channels"] | MipChain,
    uv: Float[ArrayLike, "*#batch 2"],
    *,
    uv_derivatives: tuple[Float[ArrayLike, "*#batch 2"], Float[ArrayLike, "*#batch 2"]]
    | None = None,
    filter: str = "linear",
    mag_filter: str | None = None,
    mip_filter: str = "linear",
    wrap: tuple[str, str] = ("repeat", "repeat"),
    transform: Float[ArrayLike, "*#batch 3 3"] | None = None,
    lod_bias: float = 0.0,
) -> Float[Array, "*batch channels"]:
    r"""Filtered texture lookup at texture coordinates ``uv`` (OpenGL/glTF sampling).

    With a ``transform`` :math:`M` (:func:`texture_transform_matrix`),
    :math:`(u, v, 1) \leftarrow M (u, v, 1)` and the derivatives by its 2x2 part.
    Then, without ``uv_derivatives`` (or with a single level), level 0 is sampled
    with ``mag_filter``. With them, :math:`\lambda = \log_2\rho + \text{bias}`
    (module docstring): :math:`\lambda \le 0` samples level 0 with
    ``mag_filter``; otherwise ``mip_filter`` picks level(s)
    :math:`\lambda` clamped to ``[0, num_levels - 1]``, each sampled with
    ``filter``, the ``"linear"`` mip filter blending
    :math:`(1 - f)\,c_{\lfloor\lambda\rfloor} + f\,c_{\lfloor\lambda\rfloor+1}`,
    :math:`f = \lambda - \lfloor\lambda\rfloor`.

    Bilinear filtering reproduces an affine function of the texel centres exactly
    (away from wrapped edges); the weights are the fractional parts
    :math:`f_x = uW - \tfrac12 - \lfloor uW - \tfrac12 \rfloor`.

    Gradient contract: differentiable w.r.t. the texels (``image_or_mips``; the
    texels that a lookup touches get its filter weights) and w.r.t. ``uv`` and
    ``transform`` through the bilinear weights (piecewise linear: the derivative
    jumps at texel centres, and is zero for ``"nearest"``); w.r.t.
    ``uv_derivatives`` only through the trilinear blend factor :math:`f` (zero
    where :math:`\lambda` is clamped or the mip filter is not ``"linear"``).
    Level choice and texel indices are discrete (no gradient). Never NaN, also
    at uv edges and for zero derivatives.

    Args:
        image_or_mips: A ``(height, width, channels)`` image (one level) or a
            :class:`MipChain` from :func:`build_mips` (built once and kept).
            Values are filtered as given: decode colour textures first.
        uv: Texture coordinates, glTF convention (``(0, 0)`` top-left).
        uv_derivatives: ``(duv/dx, duv/dy)``, per-pixel screen-space
            derivatives of ``uv`` (``GBuffer.uv_dx``, ``uv_dy``); ``None`` for no
            minification.
        filter: Minification filter within a level, one of :data:`FILTERS`.
        mag_filter: Magnification filter, one of :data:`FILTERS`; ``None`` means
            ``filter``.
        mip_filter: Filter between levels, one of :data:`MIP_FILTERS`.
        wrap: Wrap modes ``(s, t)`` along :math:`u` and :math:`v`, names of
            :data:`WRAP_MODES`.
        transform: KHR_texture_transform matrix applied to ``uv``, or ``None``.
        lod_bias: Added to :math:`\lambda` (levels; positive is blurrier).

    Returns:
        The filtered texel values, channels as the texture's.

    Raises:
        ValueError: For an unknown filter or wrap name, or an image that is not
            ``(height, width, channels)``.

    References:
        Segal, Akeley. "The OpenGL Graphics System: A Specification (Version 4.6
        Core Profile)", Khronos, 2019, section 8.14.
        https://registry.khronos.org/OpenGL/specs/gl/glspec46.core.pdf

    Examples:
        >>> import jax.numpy as jnp
        >>> image = jnp.array([[[0.0], [1.0]], [[2.0], [3.0]]])  # 2 x 2, 1 channel
        >>> uv = jnp.array([[0.25, 0.25], [0.5, 0.5], [1.25, 0.25]])
        >>> texture(image, uv)[:, 0].tolist()  # texel centre, middle, repeat
        [0.0, 1.5, 0.0]
        >>> texture(image, uv, wrap=("clamp_to_edge", "repeat"), filter="nearest")[
        ...     :, 0].tolist()
        [0.0, 3.0, 1.0]
    """
    mag = filter if mag_filter is None else mag_filter
    _check_choice("filter", filter, FILTERS)
    _check_choice("mag_filter", mag, FILTERS)
    _check_choice("mip_filter", mip_filter, MIP_FILTERS)
    if len(wrap) != 2:
        raise ValueError(f"wrap must be a pair (s, t) of wrap modes, got {wrap!r}")
    for name in wrap:
        _check_choice("wrap mode", name, list(WRAP_MODES))
    if isinstance(image_or_mips, MipChain):
        chain = image_or_mips
    else:
        image = jnp.asarray(image_or_mips)
        if image.ndim != 3:
            raise ValueError(
                "image_or_mips must be a (height, width, channels) image or a "
                f"MipChain, got an array of shape {image.shape}"
            )
        chain = object.__new__(MipChain)
        object.__setattr__(chain, "texels", image.reshape(-1, image.shape[-1]))
        object.__setattr__(chain, "shapes", ((image.shape[0], image.shape[1]),))
    uv = jnp.asarray(uv)
    if not jnp.issubdtype(uv.dtype, jnp.floating):
        uv = uv.astype(chain.texels.dtype)
    shapes = [uv.shape[:-1]]
    derivs = None
    if uv_derivatives is not None:
        derivs = (jnp.asarray(uv_derivatives[0]), jnp.asarray(uv_derivatives[1]))
        shapes += [d.shape[:-1] for d in derivs]
    m = None if transform is None else jnp.asarray(transform)
    if m is not None:
        shapes.append(m.shape[:-2])
    batch = jnp.broadcast_shapes(*shapes)
    uv = jnp.broadcast_to(uv, (*batch, 2))
    if derivs is not None:
        derivs = (
            jnp.broadcast_to(derivs[0], (*batch, 2)),
            jnp.broadcast_to(derivs[1], (*batch, 2)),
        )
    if m is not None:
        a = jnp.broadcast_to(m[..., :2, :2], (*batch, 2, 2))

        def linear(x: Array) -> Array:
            return a[..., 0] * x[..., 0:1] + a[..., 1] * x[..., 1:2]

        uv = linear(uv) + jnp.broadcast_to(m[..., :2, 2], (*batch, 2))
        if derivs is not None:
            derivs = (linear(derivs[0]), linear(derivs[1]))
    level0 = jnp.zeros((*uv.shape[:-1], 1), jnp.int32)

    def sample(levels: Array, name: str) -> Array:
        return _sample_levels(chain, wrap, levels, uv, name)

    if derivs is None or (chain.num_levels == 1 and filter == mag):
        return sample(level0, mag)[..., 0, :]
    lam = _lod(chain, derivs[0], derivs[1]) + lod_bias
    top = chain.num_levels - 1
    lam_c = jnp.clip(lam, 0.0, float(top))
    if mip_filter == "none" or chain.num_levels == 1:
        minified = sample(level0, filter)[..., 0, :]
    elif mip_filter == "nearest":
        # The level nearest to lambda (OpenGL: ceil(lambda + 1/2) - 1).
        near = (jnp.ceil(lam_c + 0.5) - 1.0).astype(jnp.int32)
        minified = sample(jnp.clip(near, 0, top)[..., None], filter)[..., 0, :]
    else:
        lo = jnp.floor(lam_c)
        f = (lam_c - lo)[..., None]
        lo_i = lo.astype(jnp.int32)
        both = jnp.stack([lo_i, jnp.minimum(lo_i + 1, top)], axis=-1)
        c = sample(both, filter)
        minified = c[..., 0, :] + f * (c[..., 1, :] - c[..., 0, :])
    if mag == filter:
        # With lambda <= 0 every mip filter above samples level 0 (lambda is
        # clamped to 0, the blend factor is 0) with `filter`: the magnified value.
        return minified
    magnified = sample(level0, mag)[..., 0, :]
    return jnp.where((lam > 0)[..., None], minified, magnified)


# --------------------------------------------------------------------------------------
# Tangent frames and normal mapping


def _corner_angle(a: Array, b: Array) -> Array:
    """Angle between edge vectors a and b (radians), finite for zero-length edges."""
    # atan2(|a x b|, a . b) is accurate at every angle and has finite gradients
    # except at |a x b| = 0 and a . b = 0 together (a zero edge), made safe here.
    cross = _math.cross(a, b)
    sin = _math.safe_sqrt(_math.squared_norm(cross))
    cos = _math.dot(a, b)
    ok = (sin > 0) | (cos != 0)
    return jnp.where(
        ok,
        jnp.arctan2(sin, jnp.where(ok, cos, jnp.ones_like(cos))),
        jnp.zeros_like(cos),
    )


def generate_tangents(
    positions: Float[ArrayLike, "num_vertices 3"],
    normals: Float[ArrayLike, "num_vertices 3"],
    uvs: Float[ArrayLike, "num_vertices 2"],
    triangles: Int[ArrayLike, "num_triangles 3"],
) -> Float[Array, "num_vertices 4"]:
    r"""Per-vertex glTF tangents :math:`(t, w)` from positions, normals and UVs.

    MikkTSpace's construction without its vertex splitting: per triangle, the UV
    gradient of position

    .. math::

        \frac{\partial p}{\partial u} = \frac{e_1 \Delta v_2 - e_2 \Delta v_1}{r},
        \qquad
        \frac{\partial p}{\partial v} = \frac{e_2 \Delta u_1 - e_1 \Delta u_2}{r},
        \qquad r = \Delta u_1 \Delta v_2 - \Delta u_2 \Delta v_1,

    (:math:`e_k = p_k - p_0`, :math:`\Delta u_k = u_k - u_0`) is projected on each
    corner's tangent plane (Gram-Schmidt against its vertex normal), normalised,
    and summed over the corners of a vertex weighted by the corner angle, as
    MikkTSpace does; the sum is projected and normalised again. The handedness
    :math:`w = \pm 1` is the sign that makes :math:`b = w\,(n \times t)` point
    along :math:`-\partial p / \partial v` (up the image; glTF's bitangent).

    **How close to MikkTSpace.** The result equals MikkTSpace's where each
    vertex's corners agree on handedness, which holds for glTF meshes whose
    vertices are split at UV seams and mirror lines (glTF needs that for its
    per-vertex UVs anyway). MikkTSpace additionally splits a vertex whose corners
    have mixed handedness or whose tangents diverge by more than its angular
    threshold, and welds equal vertices first; here such a vertex gets one
    averaged tangent with the handedness of the (angle-weighted) majority.
    Tested against the tangents supplied by ``NormalTangentMirrorTest``.

    Degenerate input is handled without NaN: a triangle with zero UV area
    (:math:`r = 0`) or zero area contributes nothing, and a vertex with no valid
    tangent gets an arbitrary unit tangent orthogonal to its normal (Duff et al.
    2017) with :math:`w = 1`.

    Args:
        positions: Vertex positions (any consistent space).
        normals: Vertex normals (need not be unit length).
        uvs: Texture coordinates of the normal texture, glTF convention.
        triangles: Counter-clockwise triangles, int32.

    Returns:
        Unit tangents orthogonal to the normals, and the handedness ``w`` in the
        last component.

    References:
        Mikkelsen. "Simulation of Wrinkled Surfaces Revisited". MSc thesis,
        University of Copenhagen, 2008; reference code mikktspace.c,
        http://www.mikktspace.com/

        Lengyel. "Computing Tangent Space Basis Vectors for an Arbitrary Mesh".
        Terathon Software, 2001.

    Examples:
        >>> import jax.numpy as jnp
        >>> p = jnp.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
        >>> uv = jnp.array([[0.0, 1.0], [1.0, 1.0], [0.0, 0.0]])  # v down the image
        >>> n = jnp.array([[0.0, 0.0, 1.0]] * 3)
        >>> generate_tangents(p, n, uv, jnp.array([[0, 1, 2]]))[0].tolist()
        [1.0, 0.0, 0.0, 1.0]
    """
    p = jnp.asarray(positions)
    n = _math.safe_normalize(jnp.asarray(normals, p.dtype))
    uv = jnp.asarray(uvs, p.dtype)
    tris = jnp.asarray(triangles)
    num_vertices = p.shape[0]
    p0, p1, p2 = p[tris[:, 0]], p[tris[:, 1]], p[tris[:, 2]]
    t0, t1, t2 = uv[tris[:, 0]], uv[tris[:, 1]], uv[tris[:, 2]]
    e1, e2 = p1 - p0, p2 - p0
    du1, dv1 = t1[:, 0] - t0[:, 0], t1[:, 1] - t0[:, 1]
    du2, dv2 = t2[:, 0] - t0[:, 0], t2[:, 1] - t0[:, 1]
    r = du1 * dv2 - du2 * dv1
    # Only the direction matters (it is normalised), so multiply by sign(r) rather
    # than divide by r: no division, and r = 0 gives a zero vector.
    sign_r = jnp.sign(r)[:, None]
    dpdu = (e1 * dv2[:, None] - e2 * dv1[:, None]) * sign_r
    dpdv = (e2 * du1[:, None] - e1 * du2[:, None]) * sign_r
    corners = [(p0, p1, p2), (p1, p2, p0), (p2, p0, p1)]
    t_sum = jnp.zeros_like(p)
    b_sum = jnp.zeros_like(p)
    for k, (a, b, c) in enumerate(corners):
        idx = tris[:, k]
        nk = n[idx]
        angle = _corner_angle(b - a, c - a)[:, None]

        def project(x: Array, nk: Array = nk) -> Array:
            return _math.safe_normalize(x - _math.dot(x, nk)[:, None] * nk)

        t_sum = t_sum.at[idx].add(angle * project(dpdu))
        b_sum = b_sum.at[idx].add(angle * project(dpdv))
    t = _math.safe_normalize(t_sum - _math.dot(t_sum, n)[:, None] * n)
    missing = _math.squared_norm(t) == 0
    fallback, _ = _math.orthonormal_basis(n)
    t = jnp.where(missing[:, None], fallback, t)
    handed = _math.dot(_math.cross(n, t), b_sum)
    w = jnp.where(handed > 0, -jnp.ones_like(handed), jnp.ones_like(handed))
    del num_vertices
    return jnp.concatenate([t, w[:, None]], axis=-1)


def apply_normal_map(
    texel: Float[ArrayLike, "*#batch 3"],
    normal: Float[ArrayLike, "*#batch 3"],
    tangent: Float[ArrayLike, "*#batch 4"],
    *,
    scale: Float[ArrayLike, "*#batch"] = 1.0,
) -> Float[Array, "*batch 3"]:
    r"""Shading normal from a tangent-space normal-map texel (glTF ``normalTexture``).

    .. math::

        \tilde n = (2 c - 1) \odot (s, s, 1),\qquad
        n' = \widehat{\tilde n_x\,t' + \tilde n_y\,b + \tilde n_z\,\hat n},

    with :math:`t' = \widehat{t - (t\cdot\hat n)\hat n}` (Gram-Schmidt, since
    interpolated frames are not orthogonal) and :math:`b = w\,(\hat n \times t')`
    (glTF 2.0 section 3.9.3; the sample viewer's ``getNormalInfo``).

    Gradient contract: differentiable in all inputs; zero-length results (and
    their gradients) are zero, never NaN.

    Args:
        texel: Normal-map texel in ``[0, 1]`` (linear, not colour-decoded).
        normal: Interpolated vertex normal (any length).
        tangent: Interpolated tangent :math:`(t, w)`; ``w`` is the handedness
            (its sign is used).
        scale: glTF ``normalTexture.scale``, scaling the tangent-plane part.

    Returns:
        The unit shading normal.

    References:
        The Khronos Group. "glTF 2.0 Specification", version 2.0.1, 2021,
        section 3.9.3. https://registry.khronos.org/glTF/specs/2.0/glTF-2.0.html

    Examples:
        >>> import jax.numpy as jnp
        >>> n = apply_normal_map(jnp.array([1.0, 0.5, 0.5]), jnp.array([0.0, 0.0, 1.0]),
        ...                      jnp.array([1.0, 0.0, 0.0, 1.0]))
        >>> n.tolist()  # the texel tilts the normal fully towards +t
        [1.0, 0.0, 0.0]
    """
    c = jnp.asarray(texel)
    nn = _math.safe_normalize(jnp.asarray(normal, c.dtype))
    tg = jnp.asarray(tangent, c.dtype)
    s = jnp.asarray(scale, c.dtype)
    t = tg[..., :3]
    t = _math.safe_normalize(t - _math.dot(t, nn)[..., None] * nn)
    w = jnp.where(tg[..., 3] < 0, -jnp.ones_like(tg[..., 3]), jnp.ones_like(tg[..., 3]))
    b = w[..., None] * _math.cross(nn, t)
    x = (2.0 * c[..., 0] - 1.0) * s
    y = (2.0 * c[..., 1] - 1.0) * s
    z = 2.0 * c[..., 2] - 1.0
    return _math.safe_normalize(x[..., None] * t + y[..., None] * b + z[..., None] * nn)
