"""rosbag2-compatible MCAP bags: schema text, writer, reader and the ``exo-bag`` CLI."""
