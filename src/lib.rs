//! exohal: the command-line tool's library half.
