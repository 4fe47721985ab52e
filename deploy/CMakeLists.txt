# deploy/: container, cluster and monitoring configuration. The test checks every file with
# promtool, yamllint and check_manifests.py (see check_configs.sh).
add_test(NAME deploy_check_configs
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/check_configs.sh $<TARGET_FILE:mambabev-server>)
