"""dice: covariances of a sensor's errors, predicted from its raw data by a trained run."""

from os import PathLike
from typing import Optional, Sequence, Tuple, Union, overload, Literal

import numpy as np
import numpy.typing as npt

__version__: str
# The backends this module was built with: "flex" (CPU), and "wgpu" with the cargo feature `wgpu`.
backends: list[str]

Frames = Union[npt.NDArray[np.uint8], npt.NDArray[np.float32], npt.NDArray[np.float64], Sequence[Union[str, PathLike]]]

class DiceError(Exception):
    """An error of dice, with the message the CLI prints."""

class Model:
    """A trained dice run (the directory `dice train --out` wrote), ready to predict."""

    def __init__(self, run: Union[str, PathLike], *, backend: str = "flex", method: Optional[str] = None) -> None:
        """Opens the run, checking every file its manifest records; raises DiceError
        for a missing or corrupt run, as the CLI refuses it, or for a backend not
        among `backends` ("flex", the CPU; "wgpu", a GPU, in a build with the cargo
        feature `wgpu`). predict gives the run's method (model.json's `method`, as
        `dice predict`), or `method`'s: "dice", "dice+cramer-rao" or
        "dice+cramer-rao+shift" (as `dice predict --method`)."""
    @property
    def method(self) -> str:
        """The method predict gives, under the name `dice eval` scores it."""
    @property
    def p(self) -> int:
        """The dimension p of the errors: predict returns N×p×p covariances."""
    @property
    def input_shape(self) -> Tuple[int, int]:
        """The network's input (height, width); frames of another size are resized to it."""
    @property
    def input_frames(self) -> int:
        """Frames per sample: 1, or 2 for a network that reads the pair the odometry aligned."""
    @property
    def carry_over(self) -> bool:
        """Whether the model is a carry-over network (the sequence model, network.carry_over):
        its covariance of a frame is that of e_i − A_i e_{i−1}; predict(..., carry_over=True) gives A_i."""
    @property
    def target(self) -> str:
        """What the networks give the covariance of: "error", or "error_less_shift",
        the rest e − δ after the robust shift (every method then adds δδᵀ: predict needs robust_shift)."""
    @property
    def path(self) -> str:
        """The run directory."""
    @overload
    def predict(
        self,
        images: Frames,
        *,
        previous: Optional[Frames] = None,
        guard: Literal[False] = False,
        cramer_rao: Optional[npt.NDArray[np.float64]] = None,
        robust_shift: Optional[npt.NDArray[np.float64]] = None,
        batch_size: int = 256,
    ) -> npt.NDArray[np.float64]: ...
    @overload
    def predict(
        self, images: Frames, *, previous: Optional[Frames] = None, guard: Literal[True], batch_size: int = 256
    ) -> Tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]: ...
    @overload
    def predict(
        self,
        images: Frames,
        *,
        previous: Optional[Frames] = None,
        guard: Literal[False] = False,
        carry_over: Literal[True],
        batch_size: int = 256,
    ) -> Tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]: ...
    @overload
    def predict(
        self,
        images: Frames,
        *,
        previous: Optional[Frames] = None,
        guard: Literal[True],
        carry_over: Literal[True],
        batch_size: int = 256,
    ) -> Tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]: ...
    def predict(
        self, images, *, previous=None, guard=False, cramer_rao=None, robust_shift=None, carry_over=False, batch_size=256
    ):
        """The covariance of each frame, an N×p×p float64 array in the data's units,
        equal to what `dice predict` writes for the same frames.

        images: a numpy array N×H×W of grey uint8, or float32 or float64 in [0, 1], of any size
        (resized as the CLI resizes), or a list of image paths (decoded as the CLI
        decodes them). For a pair network, previous gives each frame's previous frame
        in the same form. With guard=True (the method "dice" alone), returns the guarded
        covariances and each frame's familiarity φ (an N array).

        The model's method says what else each frame needs, and exactly that is taken:
        with the bound ("dice+cramer-rao", "dice+cramer-rao+shift"), cramer_rao, an N×p×p
        float64 array of the odometry's own bounds B = σ̂²(JᵀJ)⁻¹ for the same frames (what a
        data set's cramer-rao.csv holds), mixed in as ½(R + c·B), c the factor fitted at
        training; with the shift ("dice+cramer-rao+shift", and every method of a model
        trained on e − δ), robust_shift, an N×p float64 array of the odometry's robust shifts
        δ = z − z_robust (what a data set's robust-shift.csv holds), adding δδᵀ.

        With carry_over=True (a carry-over model only), returns the covariances and each
        frame's carry-over A_i (N×p×p) of the previous frame's error, e_i = A_i e_{i−1} + w_i,
        the covariances being those of w_i (then φ, with the guard): the network's own per frame.
        Where a run starts, take A = 0 and the stationary covariance P = A P Aᵀ + Q of that
        frame's (A, Q), as `dice predict` does."""
