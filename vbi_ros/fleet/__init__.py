"""Fleet and telematics: the detector over many bags, merged outputs, per-bridge trends, MQTT.

Install the ``fleet`` extra (dask[distributed], pyarrow, paho-mqtt)::

    pip install 'vbi_ros[fleet]'          # tests against a real broker also need: pip install amqtt

Commands::

    vbi-ros fleet BAG_DIR_OR_GLOB... --references REF_DIR -o OUT/ [--workers N] [--processes]
                  [--scheduler tcp://host:8786] [--vehicle-id-from dirname|metadata]
    vbi-ros report OUT/                   # OUT/report.html, per-bridge figures embedded
    vbi-ros mqtt-bridge [EVENTS.jsonl|-] --host H --port 1883 --spool DIR [--follow]

``OUT/`` holds ``bags/<sha256>.jsonl`` + ``.done`` (one atomic result per bag, keyed by the
content hash of its MCAP bytes: reruns skip done bags, a killed run loses and duplicates
nothing), ``events.parquet`` (one row per event: vehicle_id, trip, bag_hash, bridge_id, event,
stamp_ns, time_iso, odom_m, latitude, longitude, score, method, gps_offset_m, event_id, ...),
``events.geojson`` (RFC 7946 Points, [lon, lat]), ``bridges.json``/``bridges.csv`` (per bridge:
consensus ends with MAD, pass count, first bridge frequency combined over passes and its
trend), ``failures.jsonl`` (bags that failed, with reasons) and ``summary.json``.

MQTT: each event JSON goes to ``vbi/<vehicle_id>/bridge_events`` with QoS 1; events are
spooled on disk (fsync) before sending and forgotten only once the broker acknowledged them,
so nothing is lost across broker or publisher restarts (at-least-once; subscribers drop
duplicates by ``event_id``). From Python (e.g. a detector node)::

    from vbi_ros.fleet.mqtt import MqttConfig, SpoolingPublisher
    from vbi_ros.fleet.spool import Spool
    pub = SpoolingPublisher(Spool("/var/lib/vbi/mqtt"), MqttConfig(host="broker", port=1883)).start()
    pub.submit(event.to_json())           # returns once the event is on disk
    pub.stop(drain_timeout_s=5.0)         # what is not acknowledged stays spooled for next time

Modules: ``bags`` (discovery, content hash, vehicle id), ``ledger`` (atomic per-bag results),
``runner`` (Dask), ``process`` (default per-bag task), ``writers`` (parquet, geojson),
``aggregate`` (per-bridge consensus and indicator), ``merge``, ``report``, ``spool``, ``mqtt``,
``simfleet`` (simulated fleets for tests and benchmarks).
"""
