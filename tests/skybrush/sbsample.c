/* Test peer: reads .skyb files with libskybrush and samples them.
 *
 * Usage: sbsample DT_S STEPS FILE...
 * For each FILE, writes STEPS records to stdout: x, y, z (float32, metres) and r, g, b, has_lights
 * (uint8), sampled at k * DT_S seconds. Exits 3 naming the file and libskybrush's error code if a
 * file does not parse. Test code only: it links libskybrush, which is GPL-3, and never ships. */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

#include <skybrush/skybrush.h>

static uint8_t* read_all(const char* path, size_t* size)
{
    FILE* fp = fopen(path, "rb");
    uint8_t* buf;
    long length;
    if (!fp) return NULL;
    fseek(fp, 0, SEEK_END);
    length = ftell(fp);
    fseek(fp, 0, SEEK_SET);
    buf = malloc(length > 0 ? length : 1);
    *size = fread(buf, 1, length, fp);
    fclose(fp);
    return buf;
}

int main(int argc, char** argv)
{
    double dt;
    long steps, k;
    int i;
    if (argc < 4) {
        fprintf(stderr, "usage: sbsample DT_S STEPS FILE...\n");
        return 2;
    }
    dt = atof(argv[1]);
    steps = atol(argv[2]);
    for (i = 3; i < argc; i++) {
        size_t size;
        uint8_t* buf = read_all(argv[i], &size);
        sb_trajectory_t trajectory;
        sb_trajectory_player_t player;
        sb_light_program_t program;
        sb_light_player_t light_player;
        sb_error_t error;
        int has_lights;
        if (!buf) {
            fprintf(stderr, "%s: cannot read\n", argv[i]);
            return 3;
        }
        sb_trajectory_init(&trajectory);
        error = sb_trajectory_update_from_binary_file_in_memory(&trajectory, buf, size);
        if (error) {
            fprintf(stderr, "%s: trajectory: libskybrush error %d\n", argv[i], (int)error);
            return 3;
        }
        sb_light_program_init(&program);
        error = sb_light_program_update_from_binary_file_in_memory(&program, buf, size);
        if (error && error != SB_ENOENT) {
            fprintf(stderr, "%s: light program: libskybrush error %d\n", argv[i], (int)error);
            return 3;
        }
        has_lights = error == SB_SUCCESS;
        sb_trajectory_player_init(&player, &trajectory);
        sb_light_player_init(&light_player, &program);
        for (k = 0; k < steps; k++) {
            sb_vector3_with_yaw_t position;
            float xyz[3];
            uint8_t rgb[4] = { 0, 0, 0, (uint8_t)has_lights };
            double t = k * dt;
            if (sb_trajectory_player_get_position_at(&player, (float)t, &position)) {
                fprintf(stderr, "%s: cannot sample at %.3f s\n", argv[i], t);
                return 3;
            }
            xyz[0] = position.x / 1000.0f;
            xyz[1] = position.y / 1000.0f;
            xyz[2] = position.z / 1000.0f;
            if (has_lights) {
                /* The player runs one due command per call; the firmware calls it every few
                 * milliseconds, so where several commands fall due at this very instant (a loop's
                 * end, then a colour) call it until all of them have run. */
                unsigned long ms = (unsigned long)(t * 1000.0 + 0.5);
                sb_rgb_color_t color;
                int settle;
                for (settle = 0; settle < 15; settle++) {
                    sb_light_player_get_color_at(&light_player, ms);
                }
                color = sb_light_player_get_color_at(&light_player, ms);
                rgb[0] = color.red;
                rgb[1] = color.green;
                rgb[2] = color.blue;
            }
            fwrite(xyz, sizeof(float), 3, stdout);
            fwrite(rgb, 1, 4, stdout);
        }
        sb_light_player_destroy(&light_player);
        sb_trajectory_player_destroy(&player);
        SB_DECREF_STATIC(&program);
        SB_DECREF_STATIC(&trajectory);
        free(buf);
    }
    return 0;
}
