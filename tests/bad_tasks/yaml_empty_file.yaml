# BAD: the file has no content but this comment -> expected a mapping of task fields
