# The one place that sets the warning flags for every panoloc target.
function(panoloc_set_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Werror)
endfunction()
