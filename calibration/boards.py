"""Calibration targets: chessboard and ChArUco boards (OpenCV 5 ``cv2.aruco.CharucoDetector``),
ArUco markers, their detection, and their printable (or renderable) images.

Board frame (metres): origin at the board's outer top-left corner as printed, x along the
columns, y down the rows, z = x × y (into the board). A face-up board on the floor has z down.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from calibration.errors import InvalidOption

BoardKind = Literal["chessboard", "charuco"]
F64 = npt.NDArray[np.float64]


def aruco_dictionary(name: str) -> Any:
    """The cv2.aruco dictionary called ``name`` (e.g. "DICT_4X4_50")."""
    import cv2

    code = getattr(cv2.aruco, name, None) if name.startswith("DICT_") else None
    if not isinstance(code, int):
        known = sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_"))
        raise InvalidOption(f"ArUco dictionary {name!r} is unknown; use one of "
                            f"{', '.join(known[:6])}, ...")
    return cv2.aruco.getPredefinedDictionary(code)


@dataclass(frozen=True)
class BoardView:
    """One detection of the board: image_points (N, 2) px, object_points (N, 3) m in the board
    frame, ids (N,) of the corners (ChArUco) or None (chessboard, all corners)."""

    frame_index: int
    image_points: F64
    object_points: F64
    ids: npt.NDArray[np.int32] | None = None


@dataclass(frozen=True)
class Board:
    """A printed board: ``squares`` = (columns, rows) of squares, sizes in metres."""

    kind: BoardKind = "charuco"
    squares: tuple[int, int] = (5, 7)
    square_m: float = 0.04
    marker_m: float = 0.03
    dictionary: str = "DICT_4X4_50"
    legacy: bool = False  # ChArUco pattern of OpenCV < 4.6 / calib.io (matters for even rows)

    def validate(self) -> Board:
        if self.kind not in ("chessboard", "charuco"):
            raise InvalidOption(f"board {self.kind!r} is unknown; use chessboard or charuco")
        cols, rows = self.squares
        if cols < 3 or rows < 3:
            raise InvalidOption(f"--squares {cols}x{rows}: a board needs at least 3x3 squares")
        if not self.square_m > 0:
            raise InvalidOption(f"--square-mm {self.square_m * 1000:g}: must be > 0")
        if self.kind == "charuco" and not 0 < self.marker_m < self.square_m:
            raise InvalidOption(f"--marker-mm {self.marker_m * 1000:g} must be > 0 and smaller "
                                f"than --square-mm {self.square_m * 1000:g}")
        if self.kind == "charuco":
            aruco_dictionary(self.dictionary)
        return self

    @property
    def size_m(self) -> tuple[float, float]:
        return self.squares[0] * self.square_m, self.squares[1] * self.square_m

    @property
    def min_corners(self) -> int:
        """Fewest corners a usable view has (a chessboard is all or nothing)."""
        cols, rows = self.squares
        return (cols - 1) * (rows - 1) if self.kind == "chessboard" else 6

    def marker_ids(self) -> range:
        """ArUco ids the ChArUco board uses (empty for a chessboard)."""
        if self.kind != "charuco":
            return range(0)
        cols, rows = self.squares
        return range((cols * rows) // 2)

    def _charuco(self) -> Any:
        import cv2

        board = cv2.aruco.CharucoBoard(self.squares, self.square_m, self.marker_m,
                                       aruco_dictionary(self.dictionary))
        board.setLegacyPattern(self.legacy)
        return board

    def corner_points(self) -> F64:
        """All inner corners (N, 3) in the board frame (chessboard order: row by row)."""
        cols, rows = self.squares
        if self.kind == "charuco":
            return np.asarray(self._charuco().getChessboardCorners(), dtype=np.float64)
        g = np.array([[(c + 1) * self.square_m, (r + 1) * self.square_m, 0.0]
                      for r in range(rows - 1) for c in range(cols - 1)])
        return g

    def image(self, px_per_m: float, margin_m: float = 0.0) -> npt.NDArray[np.uint8]:
        """Gray image of the board (white margin of margin_m around it) at px_per_m."""
        w_m, h_m = self.size_m
        margin = round(margin_m * px_per_m)
        w, h = round(w_m * px_per_m), round(h_m * px_per_m)
        if self.kind == "charuco":
            img = self._charuco().generateImage((w + 2 * margin, h + 2 * margin),
                                                marginSize=margin, borderBits=1)
            return np.asarray(img, dtype=np.uint8)
        cols, rows = self.squares
        img = np.full((h + 2 * margin, w + 2 * margin), 255, np.uint8)
        ys = (np.arange(h) * rows) // h
        xs = (np.arange(w) * cols) // w
        black = ((ys[:, None] + xs[None, :]) % 2) == 0  # top-left square black
        img[margin:margin + h, margin:margin + w][black] = 0
        return img

    def detect(self, color_bgr: npt.NDArray[np.uint8], frame_index: int = 0) -> BoardView | None:
        """The board's corners in one color image, or None when too few are visible."""
        import cv2

        gray = cv2.cvtColor(color_bgr, cv2.COLOR_BGR2GRAY) if color_bgr.ndim == 3 else color_bgr
        cols, rows = self.squares
        if self.kind == "chessboard":
            pattern = (cols - 1, rows - 1)
            ok, corners = cv2.findChessboardCornersSB(
                gray, pattern, flags=cv2.CALIB_CB_ACCURACY | cv2.CALIB_CB_NORMALIZE_IMAGE)
            if not ok:
                ok, corners = cv2.findChessboardCorners(gray, pattern)
                if not ok:
                    return None
                corners = cv2.cornerSubPix(
                    gray, corners, (5, 5), (-1, -1),
                    (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3))
            return BoardView(frame_index, corners.reshape(-1, 2).astype(np.float64),
                             self.corner_points())
        detector = cv2.aruco.CharucoDetector(self._charuco())
        ch_corners, ch_ids, _, _ = detector.detectBoard(gray)
        if ch_ids is None or len(ch_ids) < self.min_corners:
            return None
        ids = ch_ids.reshape(-1).astype(np.int32)
        obj = self.corner_points()[ids]
        return BoardView(frame_index, ch_corners.reshape(-1, 2).astype(np.float64), obj, ids)


@dataclass(frozen=True)
class MarkerDetection:
    """One ArUco marker: corners (4, 2) px, clockwise from the marker's top-left."""

    marker_id: int
    corners: F64

    @property
    def center_px(self) -> tuple[float, float]:
        c = self.corners.mean(axis=0)
        return float(c[0]), float(c[1])


def detect_markers(color_bgr: npt.NDArray[np.uint8], dictionary: str,
                   exclude: range | None = None) -> dict[int, MarkerDetection]:
    """ArUco markers of ``dictionary`` in one image (ids in ``exclude``, e.g. the ChArUco
    board's own markers, are dropped)."""
    import cv2

    gray = cv2.cvtColor(color_bgr, cv2.COLOR_BGR2GRAY) if color_bgr.ndim == 3 else color_bgr
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    det = cv2.aruco.ArucoDetector(aruco_dictionary(dictionary), params)
    corners, ids, _ = det.detectMarkers(gray)
    out: dict[int, MarkerDetection] = {}
    if ids is None:
        return out
    for c, i in zip(corners, ids.reshape(-1), strict=True):
        mid = int(i)
        if exclude is not None and mid in exclude:
            continue
        out[mid] = MarkerDetection(mid, np.asarray(c, dtype=np.float64).reshape(4, 2))
    return out


def marker_image(dictionary: str, marker_id: int, px: int, quiet_px: int = 0
                 ) -> npt.NDArray[np.uint8]:
    """Gray image of one ArUco marker, px wide, with a white quiet zone of quiet_px."""
    import cv2

    img = cv2.aruco.generateImageMarker(aruco_dictionary(dictionary), marker_id, px)
    if quiet_px:
        img = cv2.copyMakeBorder(img, quiet_px, quiet_px, quiet_px, quiet_px,
                                 cv2.BORDER_CONSTANT, value=255)
    return np.asarray(img, dtype=np.uint8)
