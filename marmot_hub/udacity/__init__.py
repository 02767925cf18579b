"""The Udacity simulator bridge: drive the real (Unity) simulator with our models, score monitors
online, record LeRobot datasets.

The simulator connects over Socket.IO to port 4567, sends a `telemetry` event per frame and waits
for a `steer` (or `manual`) reply before it sends the next one (tsigalko18/ase22
`self_driving_car_drive.py`). Its Socket.IO client is old: Socket.IO protocol 4 over Engine.IO
revision 3, yet it asks for `EIO=4` in its URL. python-socketio 4.x / python-engineio 3.13 speak
that (3.14 refuses the `EIO=4` query, 4.x speaks revision 4); their websocket transport runs on
eventlet, as in ase22.

`telemetry` holds both sides' messages, `session` what the server does with each frame (model,
ThirdEye's throttle, monitors, recording), `server` the Socket.IO server, `client` a stand-in for
the simulator that drives our road world through a server over a real socket.
"""
