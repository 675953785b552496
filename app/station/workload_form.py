"""The station's workload form: the session's scale (a dropdown) and, after a person's trial, its rating.

The page creates a :class:`WorkloadForm`, calls :meth:`WorkloadForm.add_scale_choice` inside its
settings and :meth:`WorkloadForm.add_form` where the form goes, then :meth:`WorkloadForm.open` when
a person's trial ends and :meth:`WorkloadForm.close` when the next one starts. The form is that of
the session's scale (:mod:`twinscope.app.trials.workload_scales`): for OWS one slider 0..20; for
NASA-TLX six sliders 0..100 in steps of 5 and the 15 optional pairwise comparisons (all answered
give the weighted TLX, none only the raw). Submit stores it through
:meth:`~twinscope.app.trials.store.TrialStore.rate_workload` with the tab's client id as the rater;
a second submit for the same trial (another tab) is refused by the store and that tab is told so.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import viser

from twinscope.app.trials.store import TrialStore
from twinscope.app.trials.workload_scales import (
    OWS_MAX,
    PAIRS,
    SUBSCALE_LABELS,
    SUBSCALES,
    TLX_MAX,
    TLX_STEP,
    OwsRating,
    TlxRating,
    TlxWeights,
    WorkloadRating,
    WorkloadScale,
    require_scale,
)
from twinscope.twin.errors import TwinscopeError

__all__ = ["SCALE_NAMES", "UNANSWERED", "WorkloadForm", "pair_label"]

SCALE_NAMES: dict[WorkloadScale, str] = {"ows": "OWS (0-20)", "nasa-tlx": "NASA-TLX"}
UNANSWERED = "-"
_SHORT = {name: SUBSCALE_LABELS[name].split(" (")[0] for name in SUBSCALES}

Tell = Callable[..., None]  # the page's _tell(client, title, body, color=...)


def pair_label(pair: tuple[str, str]) -> str:
    """A pairwise comparison's dropdown label: "mental demand or physical demand"."""
    return f"{_SHORT[pair[0]]} or {_SHORT[pair[1]]}"


class WorkloadForm:
    """The workload scale choice and the rating form of one page (the GUI is shared by every tab)."""

    def __init__(
        self, gui: viser.GuiApi, store_dir: Path, session_id: Callable[[], int | None], tell: Tell, saved: Callable[[], None]
    ) -> None:
        self._gui = gui
        self._store_dir = store_dir
        self._session_id = session_id
        self._tell = tell
        self._saved = saved
        self._lock = threading.Lock()
        self._trial: int | None = None
        self._scale: WorkloadScale = "ows"

    # --- building (the page's _build_gui) -----------------------------------------------------------
    def add_scale_choice(self) -> None:
        """The session's workload scale, a dropdown (in the page's settings)."""
        self.scale_choice = self._gui.add_dropdown("Workload scale", tuple(SCALE_NAMES.values()), initial_value=SCALE_NAMES["ows"])
        self.scale_choice.on_update(self._on_scale)

    def add_form(self) -> None:
        """The rating form, hidden until :meth:`open`."""
        gui = self._gui
        self.folder = gui.add_folder("Workload rating", visible=False)
        with self.folder:
            self.heading = gui.add_markdown("")
            self.ows = gui.add_slider("Overall workload (0-20)", 0, int(OWS_MAX), 1, 10, visible=False)
            self.tlx = {name: gui.add_slider(SUBSCALE_LABELS[name], 0, TLX_MAX, TLX_STEP, 50, visible=False) for name in SUBSCALES}
            self.pairs_folder = gui.add_folder("Pairwise: which contributed more? (optional)", expand_by_default=False, visible=False)
            with self.pairs_folder:
                self.pairs = {
                    pair: gui.add_dropdown(pair_label(pair), (UNANSWERED, _SHORT[pair[0]], _SHORT[pair[1]]), initial_value=UNANSWERED)
                    for pair in PAIRS
                }
            self.submit = gui.add_button("Submit rating", icon=viser.Icon.DEVICE_FLOPPY)
            self.status = gui.add_markdown("")
        self.submit.on_click(self._on_submit)

    # --- the page's events --------------------------------------------------------------------------
    def open(self, trial_id: int) -> None:
        """After a person's trial: the form of the session's scale, reset."""
        scale = self._session_scale()
        with self._lock:
            self._trial, self._scale = trial_id, scale
        tlx = scale == "nasa-tlx"
        self.heading.content = f"**Rate trial {trial_id}** on {SCALE_NAMES[scale]}, then Submit."
        self.ows.value = 10  # type: ignore[misc]  # viser's value has a setter; mypy sees the props' field
        self.ows.visible = not tlx
        for slider in self.tlx.values():
            slider.value = 50  # type: ignore[misc]  # as above
            slider.visible = tlx
        for dropdown in self.pairs.values():
            dropdown.value = UNANSWERED  # type: ignore[misc]  # as above
        self.pairs_folder.visible = tlx
        self.status.content = ""
        self.folder.visible = True

    def close(self) -> None:
        """A new trial started: no form until it ends."""
        with self._lock:
            self._trial = None
        self.folder.visible = False

    # --- callbacks (viser's threads) -----------------------------------------------------------------
    def _on_scale(self, event: viser.GuiEvent) -> None:
        scale = next(key for key, name in SCALE_NAMES.items() if name == self.scale_choice.value)
        session_id = self._session_id()
        if session_id is None:
            return
        try:
            with TrialStore.open(self._store_dir) as store:
                store.set_workload_scale(session_id, scale)
        except TwinscopeError as exc:
            self._tell(event.client, "Workload scale not changed", str(exc))
            return
        self._tell(event.client, "Workload scale", f"session {session_id}: the next trials are rated on {SCALE_NAMES[scale]}", color="blue")

    def _on_submit(self, event: viser.GuiEvent) -> None:
        with self._lock:
            trial_id, scale = self._trial, self._scale
        if trial_id is None:
            return
        try:
            rating = self._rating(scale)
            with TrialStore.open(self._store_dir) as store:
                store.rate_workload(trial_id, rating, rater=f"client {event.client_id}")
        except TwinscopeError as exc:
            self._tell(event.client, "Rating not saved", str(exc))
            return
        shown = f"overall workload {rating.workload:g} of 20" if isinstance(rating, OwsRating) else _tlx_text(rating)
        self.status.content = f"Trial {trial_id}: rating saved ({shown})."
        self._tell(event.client, "Rating saved", f"trial {trial_id}: {shown}", color="green")
        self._saved()

    # --- internals -----------------------------------------------------------------------------------
    def _rating(self, scale: WorkloadScale) -> WorkloadRating:
        if scale == "ows":
            return OwsRating(overall=float(self.ows.value))
        answered = {pair: _choice(pair, dropdown.value) for pair, dropdown in self.pairs.items() if dropdown.value != UNANSWERED}
        weights = TlxWeights.from_choices(answered) if answered else None
        return TlxRating(**{name: int(slider.value) for name, slider in self.tlx.items()}, weights=weights)

    def _session_scale(self) -> WorkloadScale:
        session_id = self._session_id()
        if session_id is None:
            return "ows"
        with TrialStore.open(self._store_dir) as store:
            return require_scale(store.session(session_id).workload_scale)


def _choice(pair: tuple[str, str], shown: Any) -> str:
    """The subscale a pairwise dropdown's shown value stands for."""
    return pair[0] if shown == _SHORT[pair[0]] else pair[1]


def _tlx_text(rating: TlxRating) -> str:
    weighted = "" if rating.weighted is None else f", weighted {rating.weighted:.1f}"
    return f"NASA-TLX raw {rating.raw:.1f}{weighted} of 100"
