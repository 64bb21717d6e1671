"""Animations by the key-frame method (section 6): coherence, chunks, files, errors."""

from fractions import Fraction

import numpy as np
import pytest
from PIL import Image
from synthetic import flat_shapes

import vitrail
from vitrail import Animator, KeyFrames, ParamError, Params, animate, interpolate
from vitrail._animate import initial_sites, optimize_key_frame, render_frame
from vitrail._pixels import ImageError, to_working
from vitrail.cli import main

# Tiny frames and a short optimisation keep every test fast.
FAST = dict(cell_size=8, global_iterations=5, local_sweeps=3)
FAST_CLI = ["--cell-size", "8", "--global-iterations", "5", "--local-sweeps", "3", "-q"]
H, W = 32, 48


def clip(n: int, step: int = 2) -> list[np.ndarray]:
    """A pan across flat shapes: frame i is shifted ``step * i`` pixels to the left."""
    scene = (flat_shapes(64, 128) * 255).astype(np.uint8)
    return [scene[8 : 8 + H, step * i : step * i + W].copy() for i in range(n)]


def run(frames, key_every, **kw):
    params = Params(key_every=key_every, **FAST)
    return dict(animate(frames, params, **kw))


def key_patterns(frames, params, keys):
    sites = initial_sites(frames[0].shape[:2], params)
    return {k: optimize_key_frame(frames[k], sites, params) for k in keys}


# --- the key-frame method ---------------------------------------------------------------


def test_key_frame_schedule():
    k = KeyFrames(4, first=1, last=10)
    assert k.keys() == [1, 5, 9, 10]
    assert [i for i in range(1, 11) if k.is_key(i)] == [1, 5, 9, 10]
    assert (k.previous_key(7), k.next_key(7), k.next_key(10)) == (5, 9, 10)
    assert KeyFrames(1, 0, 3).keys() == [0, 1, 2, 3]
    assert KeyFrames(4, 0, 8).keys(4, 8) == [4, 8]
    k.check_range(5, 10)
    k.check_range(9, None)
    with pytest.raises(ValueError, match="must start on a key frame, and 3 is not one.*use 1 or 5"):
        k.check_range(3, 9)
    with pytest.raises(ValueError, match="must end on a key frame, and 7 is not one"):
        k.check_range(1, 7)


def test_interpolated_frames_lie_exactly_between_their_key_frames():
    frames = clip(9)
    params = Params(key_every=4, **FAST)
    keys = key_patterns(frames, params, [0, 4, 8])
    a, b = keys[4], keys[8]
    assert not np.array_equal(a.xy, b.xy), "the sites should move between these key frames"
    for i in (5, 6, 7):
        t = (i - 4) / 4
        s = interpolate(a, b, t)
        assert np.array_equal(s.centres, a.centres + t * (b.centres - a.centres))
        expected = a.colors.astype(np.float64) + t * (b.colors - a.colors.astype(np.float64))
        np.testing.assert_allclose(s.colors, expected, rtol=0, atol=1e-7)
    mid = interpolate(a, b, 0.5)
    np.testing.assert_allclose(mid.centres - a.centres, b.centres - mid.centres, atol=1e-12)
    np.testing.assert_allclose(mid.colors - a.colors, b.colors - mid.colors, atol=1e-7)
    # And the pipeline draws exactly these sites, each frame from its own diagram.
    out = run(frames, 4)
    layout = to_working(frames[0])[2]
    for i in (5, 6, 7):
        drawn = render_frame(interpolate(a, b, (i - 4) / 4), params, layout)
        assert np.array_equal(out[i], drawn)
    assert np.array_equal(out[4], vitrail.render(a, params, like=frames[4]))
    # vitrail.render draws FrameSites as it draws a Pattern.
    assert np.array_equal(out[6], vitrail.render(interpolate(a, b, 0.5), params, like=frames[6]))


def test_steady_key_frames_agree_more_with_one_another():
    # A pan of 1 px a frame across a photo: with steadiness, a site moves only for a
    # clear gain, so consecutive key frames put their sites nearer to one another.
    from importlib import resources

    with resources.as_file(resources.files("vitrail") / "data" / "chelsea.png") as path:
        photo = np.asarray(Image.open(path).convert("RGB"))
    frames = [photo[40:168, 60 + d : 188 + d] for d in range(4)]

    def shift(steadiness):
        params = Params(cell_size=10, steadiness=steadiness)
        sites = initial_sites(frames[0].shape[:2], params)
        xy = [optimize_key_frame(f, sites, params).centres for f in frames]
        return np.mean(
            [np.linalg.norm(b - a, axis=1).mean() for a, b in zip(xy, xy[1:], strict=False)]
        )

    assert shift(0.01) < 0.9 * shift(0.0)


def test_site_ids_are_the_same_in_every_frame():
    frames = clip(9)
    params = Params(key_every=4, **FAST)
    keys = key_patterns(frames, params, [0, 4, 8])
    n = len(initial_sites((H, W), params))
    for pattern in keys.values():
        assert np.array_equal(pattern.ids, np.arange(n))
    for i in range(9):
        ka, kb = (i // 4) * 4, min((i // 4) * 4 + 4, 8)
        s = interpolate(keys[ka], keys[kb], (i - ka) / 4)
        assert np.array_equal(s.ids, np.arange(n))


def test_a_chunk_computed_alone_equals_the_same_frames_of_a_whole_run():
    frames = clip(11)
    whole = run(frames, 4, last=10)
    middle = run(frames[4:9], 4, start=4)
    assert sorted(middle) == [4, 5, 6, 7, 8]
    for i, image in middle.items():
        assert np.array_equal(image, whole[i]), i
    tail = run(frames[8:], 4, start=8)  # ends on the last frame, a key frame
    for i, image in tail.items():
        assert np.array_equal(image, whole[i]), i


def test_identical_frames_give_identical_output_frames():
    frames = [clip(1)[0]] * 9
    out = run(frames, 4)
    assert len(out) == 9
    for i in range(1, 9):
        assert np.array_equal(out[i], out[0]), i


def test_per_frame_option_optimises_every_frame():
    frames = clip(3)
    params = Params(key_every=1, **FAST)
    out = run(frames, 1)
    keys = key_patterns(frames, params, [0, 1, 2])
    for i in range(3):
        assert np.array_equal(out[i], vitrail.render(keys[i], params, like=frames[i]))


def test_workers_give_the_same_frames_in_order():
    frames = clip(9)
    params = Params(key_every=2, **FAST)
    one = list(animate(frames, params, workers=1))
    two = list(animate(frames, params, workers=2))
    assert [i for i, _ in two] == list(range(9))
    for (i, a), (j, b) in zip(one, two, strict=True):
        assert i == j and np.array_equal(a, b)


def test_frames_stream_through():
    """Frames are read as they are needed: at most a key-frame interval ahead."""
    frames = clip(13)
    read = []

    def source():
        for i, f in enumerate(frames):
            read.append(i)
            yield f

    for i, _ in animate(source(), Params(key_every=4, **FAST)):
        assert len(read) <= i + 4 + 1


def test_host_api_returns_frames_as_soon_as_they_can_be_drawn():
    frames = clip(9)
    params = Params(key_every=4, **FAST)
    with Animator(params, first=1, last=9) as animator:
        got = [[i for i, _ in animator.push(n, f)] for n, f in enumerate(frames, start=1)]
        rest = [i for i, _ in animator.finish()]
    assert got == [[1], [], [], [], [2, 3, 4, 5], [], [], [], [6, 7, 8, 9]]
    assert rest == []
    # Frames that stop early (a cancelled render): the last one becomes a key frame.
    with Animator(params, first=1, last=9) as animator:
        got = [i for n, f in enumerate(frames[:6], start=1) for i, _ in animator.push(n, f)]
        assert got == [1, 2, 3, 4, 5]
        assert [i for i, _ in animator.finish()] == [6]


def test_crossing_sites_are_kept_apart():
    params = Params()
    a = vitrail.Pattern((8, 8), [0, 1, 2], [[0, 0], [2, 0], [5, 6]], np.eye(3), None, params)
    b = vitrail.Pattern((8, 8), [0, 1, 2], [[2, 0], [0, 0], [5, 6]], np.eye(3), None, params)
    s = interpolate(a, b, 0.5)
    assert 0 < np.hypot(*(s.centres[0] - s.centres[1])) < 1e-4
    out = render_frame(s, params)
    assert out.shape == (8, 8, 3) and np.isfinite(out).all()


# --- files and the command line ---------------------------------------------------------


@pytest.fixture
def frame_dir(tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    for i, f in enumerate(clip(9), start=1):
        Image.fromarray(f).save(folder / f"shot{i}.png")  # unpadded: natural order matters
    return folder


def read_frames(folder):
    return {int(p.stem.split("_")[-1]): np.asarray(Image.open(p)) for p in folder.glob("*.png")}


def test_cli_image_sequence_in_natural_order(tmp_path, frame_dir):
    out = tmp_path / "out"
    assert main(["animate", str(frame_dir), "-o", f"{out}/", "--key-every", "4", *FAST_CLI]) == 0
    got = read_frames(out)
    expected = run(clip(9), 4, first=1, last=9)
    assert sorted(got) == list(range(1, 10))
    for i in got:
        assert np.array_equal(got[i], expected[i]), i


def test_cli_chunks_give_the_frames_of_a_whole_run(tmp_path, frame_dir):
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    args = ["--key-every", "4", "--workers", "1", *FAST_CLI]
    assert main(["animate", str(frame_dir), "-o", f"{whole}/", *args]) == 0
    parts.mkdir()
    for chunk in ("1-5", "5-9"):
        pattern = str(parts / "glass_####.png")
        assert main(["animate", str(frame_dir), "-o", pattern, "--frames", chunk, *args]) == 0
    a, b = read_frames(whole), read_frames(parts)
    assert sorted(a) == sorted(b) == list(range(1, 10))
    for i in a:
        assert np.array_equal(a[i], b[i]), i


@pytest.mark.parametrize("suffix, unit", [(".gif", 10), (".webp", 1)])
def test_cli_animated_image_keeps_frames_and_rate(tmp_path, frame_dir, suffix, unit):
    out = tmp_path / ("glass" + suffix)
    args = ["--key-every", "4", "--fps", "12", *FAST_CLI]
    assert main(["animate", str(frame_dir), "-o", str(out), *args]) == 0
    with Image.open(out) as im:
        assert im.n_frames == 9
        total = 0
        for k in range(im.n_frames):
            im.seek(k)
            im.load()  # WebP reads a frame's duration with its pixels
            total += im.info["duration"]
    assert abs(total - 9 * 1000 / 12) <= unit
    assert not list(tmp_path.glob(".*part*"))


def test_video_round_trip_keeps_frame_count_and_rate(tmp_path, frame_dir):
    av = pytest.importorskip("av")
    from vitrail.cli._sequence import VideoWriter

    src = tmp_path / "in.mp4"
    with VideoWriter(src, Fraction(30000, 1001)) as writer:
        for i, f in enumerate(clip(9)):
            writer.write(i, f)
    out = tmp_path / "glass.mkv"
    assert main(["animate", str(src), "-o", str(out), "--key-every", "4", *FAST_CLI]) == 0
    with av.open(str(out)) as container:
        stream = container.streams.video[0]
        rate = stream.average_rate
        n = sum(1 for _ in container.decode(stream))
        assert (stream.width, stream.height) == (W, H)
    assert n == 9 and rate == Fraction(30000, 1001)


def test_interrupt_leaves_no_partial_output(tmp_path, frame_dir, monkeypatch, capsys):
    from vitrail import _animate

    real = _animate.Animator.push

    def push(self, index, image):
        if index == 6:
            raise KeyboardInterrupt
        return real(self, index, image)

    monkeypatch.setattr(_animate.Animator, "push", push)
    out = tmp_path / "glass.gif"
    assert main(["animate", str(frame_dir), "-o", str(out), *FAST_CLI]) == 130
    assert "interrupted; nothing was written" in capsys.readouterr().err
    assert not out.exists()
    assert not list(tmp_path.glob(".*part*"))


# --- bad input ----------------------------------------------------------------------------


def test_key_every_below_one_is_refused(tmp_path, frame_dir, capsys):
    with pytest.raises(ParamError, match="key_every: 0 is outside the allowed range 1 to"):
        Params(key_every=0)
    with pytest.raises(ParamError, match="key_every"):
        KeyFrames(0)
    code = main(["animate", str(frame_dir), "-o", f"{tmp_path}/o/", "--key-every", "0", "-q"])
    assert code == 2
    assert "key_every: 0 is outside the allowed range" in capsys.readouterr().err


def test_empty_folder(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["animate", str(tmp_path / "empty"), "-o", f"{tmp_path}/o/", "-q"]) == 2
    assert "the folder has no image files" in capsys.readouterr().err


def test_mixed_sizes(tmp_path, frame_dir, capsys):
    Image.new("RGB", (50, 32)).save(frame_dir / "shot5.png")
    out = tmp_path / "glass.gif"
    assert main(["animate", str(frame_dir), "-o", str(out), *FAST_CLI]) == 2
    err = capsys.readouterr().err
    assert "shot5.png is 50x32 RGB but" in err and "shot1.png is 48x32 RGB" in err
    assert "every frame must have the same size" in err
    assert not out.exists() and not list(tmp_path.glob(".*part*"))
    # The engine checks too, for hosts that push frames themselves.
    with Animator(Params(**FAST)) as animator:
        animator.push(0, clip(1)[0])
        with pytest.raises(ImageError, match="frame 1 is 50x32 but frame 0 is 48x32"):
            animator.push(1, np.zeros((32, 50, 3), np.uint8))
        with pytest.raises(ImageError, match="frame 1 is RGB\\+alpha but frame 0 is RGB"):
            animator.push(1, np.zeros((32, 48, 4), np.uint8))


def test_unreadable_frame(tmp_path, frame_dir, capsys):
    (frame_dir / "shot4.png").write_bytes(b"not a png")
    assert main(["animate", str(frame_dir), "-o", f"{tmp_path}/o/", *FAST_CLI]) == 2
    err = capsys.readouterr().err
    assert "shot4.png: not an image file" in err


@pytest.mark.parametrize(
    "inputs, message",
    [
        (["missing/*.png"], "no files match"),
        (["nothing.png"], "no such file"),
        (["in/shot1.png"], "is a single image, not an animation"),
    ],
)
def test_bad_inputs(tmp_path, frame_dir, monkeypatch, capsys, inputs, message):
    monkeypatch.chdir(tmp_path)
    assert main(["animate", *inputs, "-o", "o/", "-q"]) == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize(
    "frames, message",
    [
        ("3-9", "must start on a key frame, and 3 is not one"),
        ("1-7", "must end on a key frame, and 7 is not one"),
        ("x", "write the range as A-B"),
        ("20-", "outside the animation's frames"),
    ],
)
def test_bad_frame_range(tmp_path, frame_dir, capsys, frames, message):
    args = ["--frames", frames, "--key-every", "4", *FAST_CLI]
    assert main(["animate", str(frame_dir), "-o", f"{tmp_path}/o/", *args]) == 2
    assert message in capsys.readouterr().err


def test_frames_out_of_order_and_bad_start():
    with pytest.raises(ValueError, match="start on a key frame, and 2 is not one"):
        Animator(Params(key_every=4), first=0, start=2)
    with pytest.raises(ValueError, match="workers must be"):
        Animator(Params(), workers=0)
    with Animator(Params(**FAST)) as animator:
        with pytest.raises(ValueError, match="frame 3 was pushed but frame 0 was expected"):
            animator.push(3, clip(1)[0])


def test_refuses_to_overwrite_input_frames(tmp_path, frame_dir, capsys):
    pattern = str(frame_dir / "shot#.png")
    assert main(["animate", str(frame_dir), "-o", pattern, *FAST_CLI]) == 2
    assert "would overwrite the input file" in capsys.readouterr().err
