"""``python -m tacmamba record``: a live force sensor on a serial port, recorded as one 100 Hz NPZ per episode.

Modules: ``line_parser`` (text lines as hobby boards print them), ``wire_source`` (tacwire raw-sample frames),
``sample_timeline`` (device-clock indices, gaps and drops), ``resampling`` (polyphase to 100 Hz),
``episode_writer`` (the NPZ with its metadata), ``serial_link`` (opening and re-opening the port),
``recorder`` (the loop), ``record_cli`` (the command line).
"""
