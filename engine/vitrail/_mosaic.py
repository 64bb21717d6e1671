"""Public entry points: optimise a pattern, refine an edited one, render, or all at once."""

from __future__ import annotations

import contextlib
import importlib
import logging
from collections.abc import Iterator

import numpy as np

from ._pattern import Pattern
from ._pixels import ImageError, from_working, to_working
from ._progress import ProgressCallback, Reporter
from ._render import check_glass_shows, render_mosaic
from ._voronoi import CpuBackend
from .schema import ParamError, Params

__all__ = ["optimize", "refine", "render", "stained_glass", "flat_image"]

log = logging.getLogger("vitrail")
# (asked, chosen) pairs already logged: a batch or an animation says it once a process.
_said: set[tuple[str, str]] = set()


def _params(params: Params | None, overrides: dict) -> Params:
    p = Params() if params is None else params
    if not isinstance(p, Params):
        raise TypeError(f"params must be a vitrail.Params, not {type(p).__name__}")
    return p.replace(**overrides) if overrides else p


def _gl():
    """The GL backend package, or None in a build without it (the GIMP bundle leaves it
    out: GIMP's Python has no moderngl).  vitrail.gl imports moderngl only when it makes
    a context."""
    name = f"{__package__}.gl"
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError as e:
        if e.name != name:  # vitrail.gl is there but something it imports is not
            raise
        return None


@contextlib.contextmanager
def _gl_thread(params: Params) -> Iterator[None]:
    """The block of work that may use GL: in a thread other than the main one, the
    thread's own GL context is released when the block ends (see vitrail.gl)."""
    gl = None if params.backend == "cpu" else _gl()
    if gl is None:
        yield
        return
    with gl.thread_scope():
        yield


def _backend(params: Params):
    """The backend ``params.backend`` asks for, logged (INFO) the first time it is chosen."""
    backend = _choose_backend(params)
    said = (params.backend, backend.name)
    if said not in _said:
        _said.add(said)
        log.info("vitrail: backend: %s (asked for %s)", backend.name, params.backend)
    return backend


def _choose_backend(params: Params):
    # See _voronoi.VoronoiBackend.
    if params.backend == "cpu":
        return CpuBackend()
    gl = _gl()
    if gl is None:
        if params.backend == "gl":
            raise ParamError(_NO_GL)
        return CpuBackend()  # auto: the CPU, as where OpenGL 4.5 is missing
    return gl.choose_backend(params.backend)


_NO_GL = (
    "backend: 'gl' is not part of this build of vitrail (the GIMP filter has the CPU "
    "backend only); use auto or cpu"
)


def optimize(
    image: np.ndarray,
    params: Params | None = None,
    *,
    density: np.ndarray | None = None,
    progress: ProgressCallback | None = None,
    **overrides,
) -> Pattern:
    """Generate the mosaic pattern of ``image`` (sections 3-4 of the paper).

    Parameters
    ----------
    image : (H, W) or (H, W, C) array, C in 1..4, uint8/uint16/float32/float64
        The reference image.  Fully transparent pixels do not pull cell colours.
    params : Params, optional
        Parameters; keyword ``overrides`` replace single values (``cell_size=12``).
    density : (H, W) array, optional
        Bright where cells should be smaller (section 4.1); see ``density_strength``.
    progress : callable, optional
        ``progress(stage, fraction)``; return False to cancel (raises :class:`Cancelled`).

    Returns
    -------
    Pattern
        Sites with stable IDs and cell colours.

    Examples
    --------
    >>> import numpy as np, vitrail
    >>> img = np.zeros((32, 32, 3), np.uint8); img[:, 16:] = 255
    >>> pattern = vitrail.optimize(img, cell_size=8)
    >>> len(pattern) > 4
    True
    """
    from . import _optimize  # with scipy.ndimage and .sparse: loaded by the first mosaic

    p = _params(params, overrides)
    color, alpha, _ = to_working(image)
    with _gl_thread(p):
        return _optimize.generate(color, alpha, p, _backend(p), Reporter(progress), density=density)


def refine(
    image: np.ndarray,
    pattern: Pattern,
    params: Params | None = None,
    *,
    progress: ProgressCallback | None = None,
    **overrides,
) -> Pattern:
    """Re-run the local step (4.3) from ``pattern``'s sites, e.g. after moving, adding or
    deleting sites by hand (section 4.4).  Site IDs are kept."""
    p = _params(params if params is not None else pattern.params, overrides)
    color, alpha, _ = to_working(image)
    if color.shape[:2] != tuple(pattern.shape):
        raise ImageError(
            f"the image is {color.shape[1]}x{color.shape[0]} but the site layout was made for "
            f"{pattern.shape[1]}x{pattern.shape[0]}; use the image the sites belong to"
        )
    from . import _optimize

    with _gl_thread(p):
        return _optimize.refine(color, alpha, pattern, p, _backend(p), Reporter(progress))


def flat_image(pattern: Pattern) -> tuple[np.ndarray, np.ndarray | None]:
    """The discrete Voronoi image of ``pattern``: float32 ``(H, W, C)`` colour and alpha."""
    labels = CpuBackend().labels(pattern.xy, pattern.shape)
    color = pattern.colors[labels]
    alpha = None if pattern.alpha is None else pattern.alpha[labels]
    return color, alpha


def render(
    pattern: Pattern,
    params: Params | None = None,
    *,
    like: np.ndarray | None = None,
    progress: ProgressCallback | None = None,
    **overrides,
) -> np.ndarray:
    """Render the mosaic of ``pattern`` with lead lines and glass (section 5).

    The effect parameters (``lead_width``, ``lead_contrast``, ``lead_color``,
    ``border_lead``, ``glass_variation``, ``seed``) and the size (``output_scale`` times
    the input's) come from ``params``, default ``pattern.params``, and ``overrides``.

    ``progress(stage, fraction)`` gets stage ``"drawing glass and lead"`` at 0 before the
    drawing and at 1 after it; returning False raises :class:`Cancelled` (before drawing,
    or, at 1, instead of returning the picture).

    Returns float32 ``(H_out, W_out, C[+1])`` in [0, 1], or, when ``like`` (the input image)
    is given, an array in ``like``'s dtype and channel layout.
    """
    p = _params(params if params is not None else pattern.params, overrides)
    check_glass_shows(pattern.shape, p)
    report = Reporter(progress)
    report("drawing glass and lead", 0.0)
    out = _render(pattern, p, like)
    report("drawing glass and lead", 1.0)
    return out


def _render(pattern: Pattern, p: Params, like: np.ndarray | None) -> np.ndarray:
    if p.backend == "gl":  # effects on the GPU; auto keeps the CPU's exact seams
        gl = _gl()
        if gl is None:
            raise ParamError(_NO_GL)
        with _gl_thread(p):
            color, alpha = gl.render_effects(pattern, p, p.output_scale)
    else:
        color, alpha = render_mosaic(pattern, p, p.output_scale)
    if like is not None:
        _, _, layout = to_working(like[:1, :1] if like.ndim >= 2 else like)
        return from_working(color, alpha, layout)
    return color if alpha is None else np.concatenate([color, alpha[..., None]], axis=2)


def stained_glass(
    image: np.ndarray,
    params: Params | None = None,
    *,
    density: np.ndarray | None = None,
    progress: ProgressCallback | None = None,
    **overrides,
) -> np.ndarray:
    """Optimise and render in one call; returns ``image``'s dtype and channel layout."""
    p = _params(params, overrides)
    check_glass_shows(np.shape(image)[:2], p)  # before the work, not after it
    pattern = optimize(image, p, density=density, progress=progress)
    return render(pattern, p, like=image, progress=progress)
