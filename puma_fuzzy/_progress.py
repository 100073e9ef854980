"""Progress bars for API calls that take more than a few seconds (internal).

``tqdm.auto`` draws a widget in Jupyter and text elsewhere. Without ``ipywidgets`` the
widget cannot be made (tqdm raises ImportError); the text bar is used then.
"""

from __future__ import annotations

import sys
from typing import Any

__all__ = ["interactive", "progress_bar"]


def interactive() -> bool:
    """Return True in a Jupyter kernel or when stderr is a terminal."""
    shell = sys.modules.get("IPython")
    if shell is not None:
        try:
            ip = shell.get_ipython()  # type: ignore[attr-defined]
        except AttributeError:
            ip = None
        if ip is not None and "IPKernelApp" in getattr(ip, "config", {}):
            return True
    try:
        return bool(sys.stderr.isatty())
    except (AttributeError, ValueError):
        return False


def progress_bar(show: bool | None, **kwargs: Any) -> Any:
    """Return a tqdm bar (``kwargs`` as for tqdm), or None when ``show`` is False.

    ``show=None`` shows it in an interactive session (:func:`interactive`).
    """
    if show is None:
        show = interactive()
    if not show:
        return None
    kwargs.setdefault("leave", False)
    try:
        from tqdm.auto import tqdm

        return tqdm(**kwargs)
    except ImportError:  # Jupyter without ipywidgets
        from tqdm.std import tqdm as text_tqdm

        return text_tqdm(**kwargs)
