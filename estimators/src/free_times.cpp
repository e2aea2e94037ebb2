// free-times: placeholder (issue 5, being written).
