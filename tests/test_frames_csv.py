"""frames.csv (the index of a log's camera images): exact round trip, one clear error per fault."""
import numpy as np
import pytest

from vgraph.datasets import flightlog as fl

HEADER = "frame,t_s,file\n"


def _write(tmp_path, text):
    path = tmp_path / "frames.csv"
    path.write_text(text)
    return path


def test_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.01, 0.05, 7))
    table = {"frame": np.arange(3, 10), "t_s": t,
             "file": np.array([f"frames/{k:06d}.png" for k in range(3, 10)], dtype=object)}
    path = tmp_path / fl.FRAMES_FILE
    fl.write_frames(path, table)
    assert path.read_text().splitlines()[0] == ",".join(fl.FRAME_COLUMNS)
    back = fl.read_frames(path)
    assert list(back) == list(fl.FRAME_COLUMNS)
    assert back["frame"].dtype.kind == "i" and back["file"].dtype == object
    np.testing.assert_array_equal(back["frame"], table["frame"])
    np.testing.assert_array_equal(back["t_s"], t)          # repr floats: bit-exact
    assert list(back["file"]) == list(table["file"])


def test_blank_lines_and_spaces_are_tolerated(tmp_path):
    path = _write(tmp_path, HEADER + "0, 0.0, a.png\n\n1,0.5,b.png\n")
    back = fl.read_frames(path)
    np.testing.assert_array_equal(back["frame"], [0, 1])
    assert list(back["file"]) == ["a.png", "b.png"]


@pytest.mark.parametrize("text, match", [
    ("frame,time,file\n0,0.0,a.png\n", r"line 1: header must be frame,t_s,file"),
    ("frame,t_s,file,extra\n0,0.0,a.png,1\n", r"line 1: header must be"),
    (HEADER, r"no frames"),
    (HEADER + "0,0.0\n", r"line 2: 2 fields, expected 3"),
    (HEADER + "0,0.0,a.png\n1,soon,b.png\n", r"line 3: non-numeric value 'soon' in column t_s"),
    (HEADER + "0,0.0,a.png\n1,nan,b.png\n", r"line 3: non-finite value nan in column t_s"),
    (HEADER + "0.5,0.0,a.png\n", r"line 2: non-integer frame 0.5"),
    (HEADER + "-1,0.0,a.png\n", r"line 2: negative frame -1"),
    (HEADER + "0,0.0, \n", r"line 2: empty file name"),
    (HEADER + "0,0.0,a.png\n1,0.0,b.png\n", r"line 3: t_s must be strictly increasing"),
    (HEADER + "0,0.0,a.png\n\n0,0.1,b.png\n", r"line 4: frame must be strictly increasing"),
])
def test_broken_files_name_the_line(tmp_path, text, match):
    with pytest.raises(fl.LogFormatError, match=match):
        fl.read_frames(_write(tmp_path, text))


def test_missing_file_is_a_log_format_error(tmp_path):
    with pytest.raises(fl.LogFormatError, match="missing file"):
        fl.read_frames(tmp_path / "frames.csv")


def test_writer_rejects_what_it_cannot_write(tmp_path):
    path = tmp_path / "frames.csv"
    good = {"frame": [0, 1], "t_s": [0.0, 0.1], "file": ["a.png", "b.png"]}
    with pytest.raises(fl.LogFormatError, match="lacks column"):
        fl.write_frames(path, {"frame": [0], "t_s": [0.0]})
    with pytest.raises(fl.LogFormatError, match="different lengths"):
        fl.write_frames(path, {**good, "t_s": [0.0]})
    with pytest.raises(fl.LogFormatError, match="would need CSV quoting"):
        fl.write_frames(path, {**good, "file": ["a,1.png", "b.png"]})
    with pytest.raises(fl.LogFormatError, match="non-finite value inf in column t_s"):
        fl.write_frames(path, {**good, "t_s": [0.0, np.inf]})
    with pytest.raises(fl.LogFormatError, match="non-integer frame"):
        fl.write_frames(path, {**good, "frame": [0.0, 1.5]})
    assert not path.exists()            # nothing half-written


def test_order_is_checked_on_reading(tmp_path):
    """Out-of-order frames can be written (the writer only checks well-formedness) and are then
    rejected by the reader, naming the line."""
    path = tmp_path / "frames.csv"
    fl.write_frames(path, {"frame": [0, 1], "t_s": [0.1, 0.0], "file": ["a.png", "b.png"]})
    with pytest.raises(fl.LogFormatError, match="line 3: t_s must be strictly increasing"):
        fl.read_frames(path)


def test_render_and_import_write_frames_with_the_log_format_function():
    from vgraph.datasets import euroc, render
    assert render.write_frames is fl.write_frames and euroc.write_frames is fl.write_frames
