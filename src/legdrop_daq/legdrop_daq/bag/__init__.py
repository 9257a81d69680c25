"""rosbag2 bags of the legdrop topics, without ``ros2 bag``.

:mod:`.files` writes and reads bag folders with rosbags; :mod:`.record` is
``legdrop-record`` and :mod:`.play` is ``legdrop-play``.
"""
