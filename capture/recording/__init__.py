"""The recording format (MCAP): the layouts and codecs, the output-path policy, the writer,
the reader with its salvage of truncated files, replay as a sensor source, summaries."""
