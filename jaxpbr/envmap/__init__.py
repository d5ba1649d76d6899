r"""Environment maps: loading, equirect and cube-map lookups, importance sampling.

Conventions (stated once here; every function of the package follows them):

* **World frame.** Right-handed, **+y up**, as in glTF 2.0 (section 3.4: "glTF uses
  a right-handed coordinate system ... +Y is up"), three.js and most real-time
  engines, so that environments, glTF scenes and cameras share one frame without a
  conversion. Directions point *from* the shading point *towards* the environment
  (the direction light arrives from). They need not be unit length: every mapping
  below depends on the direction only, not on its length (the zero vector maps to
  an arbitrary, finite texel).
* **Spherical angles.** The polar angle :math:`\theta \in [0, \pi]` is measured
  from +y (:math:`\cos\theta = y`); the azimuth is :math:`\phi = \operatorname{atan2}
  (z, x) \in (-\pi, \pi]`, zero towards +x and :math:`\pi/2` towards +z, so

  .. math:: \omega = (\sin\theta\cos\phi,\ \cos\theta,\ \sin\theta\sin\phi).

* **Equirectangular (latitude-longitude) images** are ``(height, width, channels)``
  arrays with ``width = 2 height`` (one texel spans the same angle
  :math:`\pi / \text{height}` in :math:`\theta` and :math:`\phi`). Row 0 is the top
  of the image, as :mod:`jaxpbr.io` reads it. The texture coordinates are

  .. math:: u = \frac{1}{2} + \frac{\phi}{2\pi}, \qquad v = \frac{\theta}{\pi},

  so ``u = 0`` (the left edge) looks along -x, the image centre ``u = 1/2`` along
  +x, ``u = 3/4`` along +z and ``u = 1/4`` along -z; ``u`` increases to the right,
  which seen from inside the sphere (looking along +x with +y up, +z is on the
  right) is not mirrored. ``v = 0`` (the top row) is +y, ``v = 1`` is -y. This is
  the mapping of three.js (``equirectUv``) and of the Khronos glTF Sample Viewer's
  panorama-to-cube-map filter, so Poly Haven maps appear as in those viewers.
* **Cube maps** are ``(6, size, size, channels)`` arrays in the OpenGL (and glTF
  ``EXT_lights_image_based``) face order +X, -X, +Y, -Y, +Z, -Z (:data:`CUBE_FACES`),
  indexed ``[face, t, s]``: axis 1 (rows) is ``t``, axis 2 (columns) is ``s``.
  The face of a direction is its major axis (ties go to x, then y), and its
  :math:`(s, t) \in [0, 1]^2` follow the OpenGL 4.6 specification, section 8.13,
  table 8.19 ("Selection of cube map images"):
  :math:`s = (s_c / |m_a| + 1) / 2`, :math:`t = (t_c / |m_a| + 1) / 2` with
  :math:`(s_c, t_c, m_a)` = +X: :math:`(-z, -y, x)`, -X: :math:`(+z, -y, x)`,
  +Y: :math:`(+x, +z, y)`, -Y: :math:`(+x, -z, y)`, +Z: :math:`(+x, -y, z)`,
  -Z: :math:`(-x, -y, z)`.
  Row 0 of the four side faces is their top (towards +y). Like every OpenGL cube
  map (the convention comes from RenderMan's left-handed frame), a face image
  displayed as stored looks mirrored when seen from inside the cube in this
  right-handed frame; it is the standard layout nonetheless, and the one cube-map
  files and GPU APIs expect.
* **Texel centres** are at half-integers: texel ``(i, j)`` (row, column) of an
  ``h x w`` image covers :math:`u \in [j/w, (j + 1)/w]`, :math:`v \in [i/h, (i +
  1)/h]` and its value belongs to the centre :math:`((j + 1/2)/w, (i + 1/2)/h)`;
  the same holds for :math:`(s, t)` on each cube face. Bilinear lookups therefore
  read a constant image exactly, and reproduce texel values at texel centres.
* **Values** are linear radiance (linear Rec.709 RGB, as :mod:`jaxpbr.color`), in
  the units of the file (relative radiance for Poly Haven maps); they must be
  finite and non-negative.
* **Dtype.** Outputs follow the floating dtype of the image (float32 by default,
  float64 under ``jax.enable_x64``); tables built from a size take a ``dtype``.
* **Broadcasting.** Lookups and samplers broadcast over the leading axes of the
  directions (or uniform numbers); ``vmap`` over a leading axis gives the same
  result. Image sizes are static (part of the array shapes).

Where things are (the layers in import order; every public name is re-exported
here, and each module derives what it computes in its docstring):

* ``_mappings``: :data:`CUBE_FACES` and the mappings between directions and
  texture coordinates (:func:`direction_to_equirect_uv`,
  :func:`equirect_uv_to_direction`, :func:`direction_to_cube`,
  :func:`cube_to_direction`);
* ``_load``: :func:`load_environment`;
* ``_texels``: every texel's centre direction and solid angle
  (:func:`equirect_texel_directions`, :func:`cube_texel_directions`,
  :func:`equirect_texel_solid_angles`, :func:`cube_texel_solid_angles`);
* ``_lookup``: :class:`CubeMap` (:func:`make_cube_map`, :func:`build_cube_mips`),
  the bilinear and trilinear lookups (:func:`lookup_equirect`,
  :func:`lookup_cube`, :func:`lookup_cube_trilinear`) and the conversions
  (:func:`equirect_to_cube`, :func:`cube_to_equirect`);
* ``_sampling``: importance sampling (:class:`EnvironmentDistribution`,
  :func:`environment_distribution`, :func:`sample_environment`,
  :func:`pdf_environment`).

**Gradient contract.** Lookups (:func:`lookup_equirect`, :func:`lookup_cube`,
:func:`lookup_cube_trilinear`) and the conversions are linear in the texel values:
their gradients with respect to the image are the interpolation weights, exact and
finite everywhere. With respect to the direction they are the derivatives of the
interpolant (piecewise smooth; kinks at texel centres, finite at the poles). The
texel solid angles are constants. The sampler's discrete texel choice has no
gradient: :func:`sample_environment` returns directions with zero gradient with
respect to the distribution (``stop_gradient``: moving a sample within its texel
is not a derivative of anything useful) and with respect to ``u`` only the
within-texel warp; the pdfs it and :func:`pdf_environment` return are
differentiable in the distribution's ``pdf`` table, and so through
:func:`environment_distribution` in the environment's texel values
(:math:`\partial p / \partial Y`, finite; zero where a texel's luminance clamps at
0).
"""

from jaxpbr.envmap._mappings import (
    CUBE_FACES,
    cube_to_direction,
    direction_to_cube,
    direction_to_equirect_uv,
    equirect_uv_to_direction,
)

# isort: split
from jaxpbr.envmap._load import (
    load_environment,
)

# isort: split
from jaxpbr.envmap._texels import (
    cube_texel_directions,
    cube_texel_solid_angles,
    equirect_texel_directions,
    equirect_texel_solid_angles,
)

# isort: split
from jaxpbr.envmap._lookup import (
    CubeMap,
    build_cube_mips,
    cube_to_equirect,
    equirect_to_cube,
    lookup_cube,
    lookup_cube_trilinear,
    lookup_equirect,
    make_cube_map,
)

# isort: split
from jaxpbr.envmap._sampling import (
    EnvironmentDistribution,
    environment_distribution,
    pdf_environment,
    sample_environment,
)

__all__ = [
    "CUBE_FACES",
    "CubeMap",
    "EnvironmentDistribution",
    "build_cube_mips",
    "cube_texel_directions",
    "cube_texel_solid_angles",
    "cube_to_direction",
    "cube_to_equirect",
    "direction_to_cube",
    "direction_to_equirect_uv",
    "environment_distribution",
    "equirect_texel_directions",
    "equirect_texel_solid_angles",
    "equirect_to_cube",
    "equirect_uv_to_direction",
    "load_environment",
    "lookup_cube",
    "lookup_cube_trilinear",
    "lookup_equirect",
    "make_cube_map",
    "pdf_environment",
    "sample_environment",
]
