"""Media: the video store (folder or S3), tus uploads, probing, serving and retention."""
