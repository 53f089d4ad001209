"""Talk: two-way audio between the console's page and the robot, over WebRTC (aiortc, in the
`console` extra), as in the paper's remote consulting (Fig. 7).

The page sends its microphone in an offer over the console's WebSocket; the robot answers with
its own sound (`play`) and records the page's (`record`). Each is a file, or a sound device
written ``FORMAT:DEVICE`` (FFmpeg's input and output devices: ``alsa:default``,
``pulse:default``). One call at a time, the operator's; it ends with a hang-up, a new call or
the operator's connection closing.
"""

from dataclasses import dataclass
from typing import Any

from tiltrack.params import ParameterError

__all__ = ["SOUND_DEVICES", "RobotTalk", "TalkSettings", "media_of"]

SOUND_DEVICES = ("alsa", "pulse")  # FFmpeg's sound devices a spec FORMAT:DEVICE may name


def media_of(spec: str) -> tuple[str, str | None]:
    """A play or record spec as (file or device, FFmpeg format or None for a file).

    Parameters
    ----------
    spec : str
        A file path, or ``FORMAT:DEVICE`` with FORMAT one of `SOUND_DEVICES`.

    Returns
    -------
    tuple of (str, str or None)
    """
    kind, _, device = spec.partition(":")
    if kind in SOUND_DEVICES and device:
        return device, kind
    return spec, None


@dataclass(frozen=True)
class TalkSettings:
    """The robot's side of talk.

    Attributes
    ----------
    play : str or None
        What the robot says: a sound file (played in a loop) or a device (`media_of`).
    record : str or None
        Where what the page says goes: a sound file (.wav) or a device.
    """

    play: str | None = None
    record: str | None = None

    def __post_init__(self) -> None:
        from pathlib import Path

        if self.play is not None and media_of(self.play)[1] is None \
                and not Path(self.play).is_file():
            raise ParameterError(f"--talk-play: {self.play!r} is not a file (or "
                                 f"{'|'.join(SOUND_DEVICES)}:DEVICE)")
        if self.record is not None and media_of(self.record)[1] is None \
                and not Path(self.record).resolve().parent.is_dir():
            raise ParameterError(f"--talk-record: no folder for {self.record!r}")


class RobotTalk:
    """One robot's audio calls, answered in the server's event loop.

    Parameters
    ----------
    settings : TalkSettings
    """

    def __init__(self, settings: TalkSettings) -> None:
        self.settings = settings
        self.calls = 0  # calls answered
        self._pc: Any = None
        self._recorder: Any = None

    async def answer(self, offer: str) -> str:
        """Answer a page's offer (ending any call before): the answer's SDP.

        Parameters
        ----------
        offer : str
            The page's SDP offer, its ICE candidates gathered.

        Returns
        -------
        str
        """
        from aiortc import RTCPeerConnection, RTCSessionDescription
        from aiortc.contrib.media import MediaBlackhole, MediaPlayer, MediaRecorder

        await self.hangup()
        pc = RTCPeerConnection()
        self._pc = pc
        if self.settings.play is not None:
            source, kind = media_of(self.settings.play)
            player = MediaPlayer(source, format=kind, loop=kind is None)
            if player.audio is not None:
                pc.addTrack(player.audio)
        if self.settings.record is not None:
            target, kind = media_of(self.settings.record)
            self._recorder = MediaRecorder(target, format=kind)
        else:
            self._recorder = MediaBlackhole()
        recorder = self._recorder

        @pc.on("track")
        def _on_track(track: Any) -> None:
            if track.kind == "audio":
                recorder.addTrack(track)

        await pc.setRemoteDescription(RTCSessionDescription(offer, "offer"))
        await pc.setLocalDescription(await pc.createAnswer())
        await recorder.start()
        self.calls += 1
        return str(pc.localDescription.sdp)

    async def hangup(self) -> None:
        """End the call, if any: the recording is closed and complete."""
        pc, recorder = self._pc, self._recorder
        self._pc = self._recorder = None
        if recorder is not None:
            await recorder.stop()
        if pc is not None:
            await pc.close()
