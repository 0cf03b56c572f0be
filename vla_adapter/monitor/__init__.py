"""Live fingertip monitor in the browser: ``python -m vla_adapter monitor``.

Data flow: a stream source (replayed recording, replayed ``.tacwire`` capture, serial port, the Python stand-in
device, or the board firmware in QEMU) -> tacwire ``FrameDecoder`` ->
:class:`~vla_adapter.monitor.monitor_state.MonitorState` (fixed-size ring buffers, link counters, the host-side
encoder when the frames carry force samples) -> :mod:`.server` (one asyncio server: the static page,
``GET /api/status`` and a websocket pushing the newest samples at >= 20 Hz) -> the page (plain canvas drawing, no
plotting library, no network at run time).
"""
