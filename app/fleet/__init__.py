"""The fleet: sessions of many chairs pooled in S3-compatible object storage (``followme sync``), and
``s3://`` paths wherever a session or checkpoint is read."""
