

# DRAEM baseline throughput (routes/baselines/draem.h); bench/compare_draem.sh runs it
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

# Photometric stereo: least-squares normal solve (1024^2 x 8, 2048^2 x 96 lights)
# and Poisson / Frankot-Chellappa integration (1024^2) on 2 threads;
# bench/compare_ps.sh runs it beside the numpy / scipy peer bench/ps_numpy.py.
add_executable(ps_bench ps_bench.cc)
ff_target_defaults(ps_bench)
target_link_libraries(ps_bench PRIVATE flawforge::lib)

# Memory bandwidth on 2 threads (read, write, streaming write, copy) at the
# normal solve's sizes: the floor under bench/compare_ps.sh's solve times.
add_executable(membw_bench membw_bench.cc)
ff_target_defaults(membw_bench)
target_link_libraries(membw_bench PRIVATE flawforge::lib)

# Judge classifier: MobileNetV2 training and inference images/s (200 px, batch
# 32, and the fast preset); bench/compare_train.sh runs it beside the PyTorch
# peer bench/train_torch.py.
add_executable(train_bench train_bench.cc)
ff_target_defaults(train_bench)
target_link_libraries(train_bench PRIVATE flawforge::learn)

# Material-aware photometric stereo beside the Lambertian and robust solvers:
# seconds per 8-light solve on 1 thread and angular errors, on a rendered scene.
add_executable(ps_material_bench ps_material_bench.cc)
ff_target_defaults(ps_material_bench)
target_link_libraries(ps_material_bench PRIVATE flawforge::lib)

# The flawforge side of bench/cycles_compare.sh: exports the displaced mesh and
# the scene for Blender (bench/cycles_scene.py) and renders flawforge's images.
add_executable(cycles_export cycles_export.cc)
ff_target_defaults(cycles_export)
target_link_libraries(cycles_export PRIVATE flawforge::lib)

# SSIM at 1024² and 4096² on 2 threads beside OpenCV's five-GaussianBlur
# recipe; bench/compare_ssim.sh adds scikit-image and checks the values agree.
add_executable(ssim_bench ssim_bench.cc)
ff_target_defaults(ssim_bench)
target_link_libraries(ssim_bench PRIVATE flawforge::lib)

# Material fitting: seconds per fit of 5 parameters to 4 photos at 256² on 2
# threads, renders per second, and the render / loss split of an evaluation.
add_executable(fit_material_bench fit_material_bench.cc)
ff_target_defaults(fit_material_bench)
target_link_libraries(fit_material_bench PRIVATE flawforge::lib)

# Route 3's diffusion UNet: training steps/s and sampling images/s at 128 px;
# bench/compare_diffusion.sh runs it beside the PyTorch peer bench/diffusion_torch.py.
add_executable(diffusion_bench diffusion_bench.cc)
ff_target_defaults(diffusion_bench)
target_link_libraries(diffusion_bench PRIVATE flawforge::learn)

# One sample in memory as flawforge.Recipe.sample makes it, one thread: the
# C++ side of bench/python_overhead.sh.
add_executable(sample_bench sample_bench.cc)
ff_target_defaults(sample_bench)
target_link_libraries(sample_bench PRIVATE flawforge::lib)

add_executable(pod_bench pod_bench.cc)
ff_target_defaults(pod_bench)
target_link_libraries(pod_bench PRIVATE flawforge::lib)
