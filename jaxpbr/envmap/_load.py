r"""Loading environment maps from image files."""

from __future__ import annotations

import os
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import DTypeLike
from jaxtyping import Array, Float

from jaxpbr import _math, io

# --------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------


def load_environment(
    path: str | os.PathLike[str], *, dtype: DTypeLike = jnp.float32
) -> Float[Array, "height width 3"]:
    r"""Read an equirectangular environment map as linear RGB radiance.

    .. math:: L(\omega) = \text{image}[\lfloor v\,h \rfloor, \lfloor u\,w \rfloor],
       \quad w = 2h

    (the texel layout of :mod:`jaxpbr.envmap`). The file is read by
    :func:`jaxpbr.io.read_image` (``.hdr``, ``.exr``; values as stored, linear),
    then checked: three channels, a 2:1 shape, finite and non-negative values.

    Args:
        path: Radiance ``.hdr`` or OpenEXR ``.exr`` file (``.png`` is read too,
            as stored: it is not linear unless written so).
        dtype: Floating dtype of the result.

    Returns:
        ``(height, 2 height, 3)`` linear radiance, row 0 the top (+y).

    Raises:
        FileNotFoundError: If ``path`` is not a file.
        ValueError: If the file cannot be read, has other than 3 channels, is not
            twice as wide as tall, or has non-finite or negative texels; the
            message names the path.

    References:
        Ward. "Real Pixels". Graphics Gems II, 1991 (the Radiance RGBE format).

        Pharr, Jakob, Humphreys. "Physically Based Rendering", 4th ed., section
        12.5.2 (image infinite lights, equirectangular radiance maps). MIT Press,
        2023. https://pbr-book.org/4ed/Light_Sources/Infinite_Area_Lights

    Examples:
        >>> import tempfile
        >>> path = io.write_hdr(tempfile.mkdtemp() + "/sky.hdr", np.ones((2, 4, 3)))
        >>> env = load_environment(path)
        >>> env.shape, env.dtype, float(env[0, 0, 0])
        ((2, 4, 3), dtype('float32'), 1.0)
    """
    file = Path(path)
    dtype = _math.float_dtype(dtype)
    image = io.read_image(file)
    height, width, channels = image.shape
    if channels != 3:
        raise ValueError(
            f"{file}: an environment map needs 3 (RGB) channels, found {channels}"
        )
    if width != 2 * height:
        raise ValueError(
            f"{file}: an equirectangular environment map must be twice as wide as "
            f"tall (2:1), got height {height} x width {width}"
        )
    negative = int(np.count_nonzero(image < 0))
    if negative:
        raise ValueError(
            f"{file}: {negative} negative texel value(s) (min {float(image.min())}); "
            "radiance must be non-negative"
        )
    # device_put of the converted NumPy array: jnp.asarray would run (and first
    # compile) a program per shape.
    return jax.device_put(np.asarray(image, dtype=_math.float_dtype(dtype)))
