"""Live operation over MQTT (``isci serve`` / ``isci replay``, the live view).

* :mod:`.messages` - topic layout, message schemas (``schemas/*.json``) and validation.
* :mod:`.dali` - IEC 62386-102 arc power levels and fade-time codes.
* :mod:`.ha` - Home Assistant MQTT discovery configs.
* :mod:`.adapter` - :class:`LiveController`, the one wrapper of the controller.
* :mod:`.engine` - :class:`LiveEngine`, the per-sample core of ``serve`` (no transport).
* :mod:`.room` - :class:`VirtualRoom`, the sensing PDs of the simulation step by step.
* :mod:`.record` - decisions -> the simulation's accounting.
* :mod:`.mqtt` - broker URL, credentials, :class:`Link` (reconnect, resubscribe, gaps).
* :mod:`.serve`, :mod:`.replay`, :mod:`.view` - the commands' bodies and the web view.
* :mod:`.broker` - a local mosquitto / amqtt broker for tests and benchmarks.
"""
