

# DRAEM baseline throughput (surface/draem.h); bench/compare_draem.sh runs it
# beside the numpy peer bench/draem_numpy.py.
add_executable(draem_bench draem_bench.cc)
ff_target_defaults(draem_bench)
target_link_libraries(draem_bench PRIVATE flawforge::lib)

# Route-1 `surface` generator throughput (512x512, 3 corrosion defects, shaded)
# on 1 and 2 threads; a plain program printing medians.
add_executable(route1_bench route1_bench.cc)
ff_target_defaults(route1_bench)
target_link_libraries(route1_bench PRIVATE flawforge::lib)

# Renderer: seconds per 8-light capture at 512² and 1024² on 2 threads, rays/s.
add_executable(render_bench render_bench.cc)
ff_target_defaults(render_bench)
target_link_libraries(render_bench PRIVATE flawforge::lib)
